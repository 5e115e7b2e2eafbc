"""Time ``cartpipe synth`` from small specimens up to the 1.2M-face target of issue 3.

Run by hand from the repository root::

    python benchmarks/bench_synth.py [--repeat N] [--keep DIR]

Each case runs ``python -m cartpipe synth ...`` in a fresh process (the user's command,
interpreter start-up and imports included). The table goes to stdout and to
``benchmarks/results/synth.txt``. The target: the 1.2M-face layer with holes, fragments,
noise and overhang in under 60 s on the 2-core reference machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy
import trimesh

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results" / "synth.txt"
TARGET_SECONDS = 60.0
TARGET_CASE = "layer-1.2M-scan"

#: Case name -> ``cartpipe synth`` arguments (without ``--out``).
CASES = {
    "layer-20k-clean": "layer --faces 20000".split(),
    "layer-200k-scan": "layer --faces 200000 --holes 8 --fragments 5 --noise 0.01 --overhang 1.5 --tissue 2.5".split(),
    "contact-1.2M": "contact --faces 1200000 --holes 8 --fragments 5 --noise 0.01".split(),
    TARGET_CASE: "layer --faces 1200000 --holes 8 --fragments 5 --noise 0.01 --overhang 1.5".split(),
}


def time_case(arguments: list[str], out: Path) -> dict:
    """Run one ``cartpipe synth`` process; return its wall and CPU time, peak memory and output."""
    started = time.perf_counter()
    process = subprocess.Popen(
        [sys.executable, "-m", "cartpipe", "synth", *arguments, "--out", str(out)],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    stderr = process.stderr.read()
    # wait4 gives this child's own resource usage (peak RSS in KiB on Linux).
    _, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - started
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode != 0:
        raise SystemExit(f"cartpipe synth {' '.join(arguments)} failed:\n{stderr.decode()}")
    document = json.loads((out / "truth.json").read_text())
    return {
        "wall_s": wall,
        "cpu_s": usage.ru_utime + usage.ru_stime,
        "peak_rss_mb": usage.ru_maxrss / 1024,
        "faces": "/".join(str(m["faces"]) for m in document["meshes"].values()),
        "output_mb": sum(f.stat().st_size for f in out.iterdir()) / 1e6,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1, help="runs per case; the fastest is reported")
    parser.add_argument("--keep", type=Path, help="keep the specimens under this folder")
    args = parser.parse_args(argv)

    lines = [
        "cartpipe synth benchmark (benchmarks/bench_synth.py)",
        f"date {time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} cores, {platform.machine()}, "
        f"load average {os.getloadavg()[0]:.1f} (other work on the machine inflates wall times)",
        f"python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"trimesh {trimesh.__version__}",
        "",
        f"{'case':<18} {'faces (per scan)':<18} {'wall s':>7} {'cpu s':>7} {'peak MB':>8} {'out MB':>7}",
    ]
    print("\n".join(lines), flush=True)
    with tempfile.TemporaryDirectory() as scratch:
        root = args.keep or Path(scratch)
        for name, arguments in CASES.items():
            runs = [time_case(arguments, root / name) for _ in range(args.repeat)]
            best = min(runs, key=lambda run: run["wall_s"])
            row = (
                f"{name:<18} {best['faces']:<18} {best['wall_s']:>7.1f} {best['cpu_s']:>7.1f} "
                f"{best['peak_rss_mb']:>8.0f} {best['output_mb']:>7.1f}"
            )
            if name == TARGET_CASE:
                verdict = "meets" if best["wall_s"] < TARGET_SECONDS else "MISSES"
                row += f"   {verdict} the {TARGET_SECONDS:.0f} s target"
            print(row, flush=True)
            lines.append(row)
    lines += ["", "command of the target case: cartpipe synth " + " ".join(CASES[TARGET_CASE]) + " --out DIR"]
    print(lines[-1])
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
