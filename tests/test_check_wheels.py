"""benchmarks/check_wheels.py, offline: the committed wheel table is the one its findings give."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def load_script():
    spec = importlib.util.spec_from_file_location("check_wheels", ROOT / "benchmarks" / "check_wheels.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_committed_table_is_rendered_from_the_committed_findings(capsys):
    script = load_script()
    assert script.main(["--from-json", str(RESULTS / "wheels.json")]) == 0
    table = capsys.readouterr().out
    assert table == (RESULTS / "wheels.md").read_text()
    rows = {line.split("|")[1].strip(" `"): [cell.strip() for cell in line.split("|")[2:-1]]
            for line in table.splitlines() if line.startswith("| `")}
    # One row per package of pyproject.toml, under the first group that names it.
    assert len(rows) == len({script.name_of(r) for r in script.requirements()})
    assert rows["matplotlib>=3.7,<4"][0] == "runtime"
    # The optional accelerators have no Linux aarch64 wheels; libigl, which serves every query, has them all.
    header = next(line for line in table.splitlines() if line.startswith("| requirement"))
    aarch64 = [cell.strip() for cell in header.split("|")[1:-1]].index("Linux aarch64") - 1
    assert rows["fcpw>=1.2,<2"][aarch64] == rows["embreex>=4.3,<5"][aarch64] == "**none**"
    assert all(cell.startswith("3.10-3.14") for cell in rows["libigl>=2.6,<3"][2:])
