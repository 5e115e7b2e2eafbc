"""``cartpipe batch`` speed-up: 20 specimens of 2 x 100k faces with ``-j 2`` against ``-j 1``.

Run by hand from the repository root::

    python benchmarks/bench_batch.py [--specimens 20] [--faces 100000] [--jobs 1 2]

Writes ``--specimens`` synthetic ``layer`` specimens (seeds 0, 1, ..., bone overhang
1 mm) into a temporary folder (not timed), then runs
``cartpipe batch pipelines/volume.yaml SPECIMENS --out OUT -j N`` once per ``--jobs``
value into a fresh OUT, timing the whole process. Reports wall time, speed-up over the
first ``--jobs`` value, the mean per-specimen seconds of ``results.csv``, and checks that
every row is ``ok`` with a volume within 0.5 % of the specimen's ``truth.json``.
Writes everything to ``benchmarks/results/batch.txt``. The machine is shared: the load
average is printed with the figures; rerun when it is low.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import subprocess
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from _common import Report, cartpipe_command, load_average  # benchmarks/ is on sys.path when run as a script

REPOSITORY = Path(__file__).resolve().parents[1]
PIPELINE = REPOSITORY / "pipelines" / "volume.yaml"
RESULTS = Path(__file__).resolve().parent / "results" / "batch.txt"
VOLUME_TOLERANCE_PERCENT = 0.5
VOLUME_COLUMN = "volume [mm^3]"


def write_specimens(folder, count, faces):
    """``count`` layer specimens ``folder/specimen_NN`` (seed NN), two generated at a time."""
    def write(seed):
        subprocess.run(cartpipe_command("synth", "layer", "--faces", str(faces), "--overhang", "1.0",
                                        "--seed", str(seed), "--out", str(Path(folder) / f"specimen_{seed:02d}")),
                       check=True, capture_output=True, cwd=REPOSITORY)

    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        list(pool.map(write, range(count)))


def true_volumes(folder):
    return {sub.name: json.loads((sub / "truth.json").read_text())["truth"]["cartilage_volume"]["value"]
            for sub in sorted(Path(folder).iterdir()) if sub.is_dir()}


def timed_batch(specimens, out_dir, jobs):
    """Wall seconds of one ``cartpipe batch`` process and the rows of its results.csv."""
    started = time.perf_counter()
    process = subprocess.run(cartpipe_command("batch", str(PIPELINE), str(specimens), "--out", str(out_dir),
                                              "-j", str(jobs)), capture_output=True, text=True, cwd=REPOSITORY)
    wall = time.perf_counter() - started
    if process.returncode != 0:
        raise RuntimeError(f"cartpipe batch -j {jobs} exited with {process.returncode}: {process.stderr[-2000:]}")
    with open(Path(out_dir) / "results.csv", newline="") as stream:
        return wall, list(csv.DictReader(stream))


def volume_errors_percent(rows, truth):
    return [100 * abs(float(row[VOLUME_COLUMN]) / truth[row["specimen"]] - 1) for row in rows]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--specimens", type=int, default=20)
    parser.add_argument("--faces", type=int, default=100_000, help="target faces per surface")
    parser.add_argument("--jobs", type=int, nargs="+", default=[1, 2], help="-j values; the first is the baseline")
    args = parser.parse_args()
    say = Report()
    say(f"bench_batch: `cartpipe batch pipelines/volume.yaml` over {args.specimens} specimens of 2 x {args.faces} "
        "faces (cartpipe synth layer --overhang 1.0 --seed 0..)")
    say(f"machine: {platform.platform()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    with tempfile.TemporaryDirectory() as workdir:
        specimens = Path(workdir) / "specimens"
        write_specimens(specimens, args.specimens, args.faces)
        truth = true_volumes(specimens)
        say()
        say("| run | wall (s) | speed-up | mean s / specimen (results.csv) | specimens ok | "
            "max volume error | load average before -> after |")
        say("|---|---:|---:|---:|---:|---:|---|")
        baseline = None
        failures = []
        for jobs in args.jobs:
            load_before = load_average()
            wall, rows = timed_batch(specimens, Path(workdir) / f"out_j{jobs}", jobs)
            baseline = baseline or wall
            ok = [row for row in rows if row["status"] == "ok"]
            errors = volume_errors_percent(ok, truth)
            failures += [f"-j {jobs}: {row['specimen']} {row['status']} {row['error']}" for row in rows
                         if row["status"] != "ok"]
            failures += [f"-j {jobs}: {row['specimen']} volume error {error:.3f} %" for row, error in zip(ok, errors)
                         if error > VOLUME_TOLERANCE_PERCENT]
            mean_seconds = sum(float(row["seconds"]) for row in ok) / max(len(ok), 1)
            say(f"| `-j {jobs}` | {wall:.1f} | {baseline / wall:.2f}x | {mean_seconds:.2f} | {len(ok)}/{len(rows)} | "
                f"{max(errors, default=float('nan')):.3f} % | {load_before} -> {load_average()} |")
    say()
    say(f"every row ok and every volume within {VOLUME_TOLERANCE_PERCENT} % of truth.json cartilage_volume: "
        f"{'yes' if not failures else 'NO'}")
    for failure in failures:
        say(f"  {failure}")
    say.save(RESULTS)


if __name__ == "__main__":
    main()
