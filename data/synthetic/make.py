"""Regenerate the committed synthetic specimens in this folder.

Run from the repository root::

    python data/synthetic/make.py

Each entry is the same as a ``cartpipe synth`` command (shown in ``COMMANDS``); the
script goes through the same code path. Keep the total under 5 MB: bigger specimens are
generated on demand, e.g. by ``benchmarks/bench_synth.py``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cartpipe.apps.synth import configure_parser, run

HERE = Path(__file__).resolve().parent

#: Specimen folder -> ``cartpipe synth`` arguments (without ``--out``).
COMMANDS = {
    "layer-clean": "layer --faces 20000 --seed 1".split(),
    "layer-scan": (
        "layer --faces 20000 --seed 2 --noise 0.01 --holes 4 --fragments 3 --overhang 1.5 --tissue 2.5"
    ).split(),
    "contact": "contact --faces 20000 --seed 3".split(),
}


def main() -> None:
    """Write every specimen of ``COMMANDS`` into this folder."""
    parser = argparse.ArgumentParser(prog="cartpipe synth")
    configure_parser(parser)
    for folder, arguments in COMMANDS.items():
        run(parser.parse_args([*arguments, "--out", str(HERE / folder)]))


if __name__ == "__main__":
    main()
