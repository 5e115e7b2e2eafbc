"""Grabner et al. (2007) Table 1 at the paper's scale: the whole ``cartpipe run`` of the volume pipeline.

Run by hand from the repository root::

    python benchmarks/bench_volume.py [--faces 300000 100000] [--repeat 3]
    python benchmarks/bench_volume.py --scaling [--faces 75000 150000 300000 600000 1200000]

For each size, writes a synthetic ``layer`` specimen (bone overhang, holes, loose
fragments, scan noise and thick rim tissue, so every cleaning step has work to do),
then runs ``cartpipe run pipelines/volume.yaml SPECIMEN --json --out OUT`` as a
subprocess ``--repeat`` times. The fastest run is reported: process wall time measured
here, per-step seconds and peak memory from the result document, steps grouped into
the rows of the paper's Table 1 (297 kT talus, 2007 Core 2 Duo), and the accuracy of
that run against the specimen's ``truth.json``. The process's peak memory is the
largest of the steps' peaks: the executor resets the kernel's high-water mark (VmHWM)
before every step, so the document's ``peak_memory_mb`` and the child's
``ru_maxrss`` only cover the last step. Writes everything to
``benchmarks/results/volume.txt``. The machine is shared: the load average is printed
with the figures; rerun when it is low.

``--scaling`` runs the sizes from 75 k to 1.2 M faces per surface instead (default
``--repeat 1``) and writes one row per size: the whole process, peak RSS, the Table 1 rows,
and the growth exponent from the previous size (1 is linear). It writes
``benchmarks/results/volume_scaling.txt`` and the log-log plot ``docs/images/volume-scaling.png``
(matplotlib, from the ``bench`` extra). Issue #18's targets: 2 x 300 kT in at most 2.0 s and
300 MB, and 2 x 1.2 MT in at most 4.4 times that and 1 GB.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import tempfile
import time
from pathlib import Path

from _common import Report, cartpipe_command, load_average  # benchmarks/ is on sys.path when run as a script

REPOSITORY = Path(__file__).resolve().parents[1]
PIPELINE = REPOSITORY / "pipelines" / "volume.yaml"
RESULTS = Path(__file__).resolve().parent / "results" / "volume.txt"
SCALING_RESULTS = RESULTS.with_name("volume_scaling.txt")
SCALING_PLOT = REPOSITORY / "docs" / "images" / "volume-scaling.png"
SCALING_SIZES = [75_000, 150_000, 300_000, 600_000, 1_200_000]
# Issue #18: the largest size may cost this many times the 300 kT run (linear would be 4), in this much memory.
SCALING_TARGET_RATIO, SCALING_TARGET_MB = 4.4, 1000.0
SPECIMEN_OPTIONS = ["--overhang", "1.5", "--holes", "4", "--fragments", "3", "--noise", "0.01",
                    "--tissue", "2.5", "--seed", "7"]

# (Table 1 row, kernels whose step seconds add up to it, the paper's seconds for the 297 kT talus)
TABLE_1 = [
    ("input", ("load",), 4.28),
    ("distance", ("distance",), 7.90),
    ("clean&fill", ("largest_component", "drop_debris", "pair_parts", "fill_holes"), 1.27),
    ("clean (trim)", ("trim_correspondence",), None),
    ("denoise (3.3)", ("denoise",), None),
    ("stitch", ("stitch",), 0.42),
    ("geometry", ("volume", "mean_thickness", "area"), 0.31),
    ("output", ("save",), 1.35),
]
PAPER_TOTAL = 15.53
# Issue #18: the whole process at 2 x 300 kT in 2.0 s and 300 MB (steps alone: 1.5 s).
TARGET_STEPS_S, TARGET_PROCESS_S, TARGET_MEMORY_MB = 1.5, 2.0, 300.0

# (pipeline result, truth.json name)
ACCURACY = [
    ("volume", "cartilage_volume"),
    ("cartilage_area", "cartilage_area"),
    ("bone_area", "bone_area"),
    ("mean_thickness", "mean_thickness_2v"),
]


def write_specimen(folder, faces):
    """The specimen of the issue's command line in ``folder``; returns its truth values by name."""
    subprocess.run(cartpipe_command("synth", "layer", "--faces", str(faces), *SPECIMEN_OPTIONS,
                                    "--out", str(folder)), check=True, capture_output=True, cwd=REPOSITORY)
    truth = json.loads((Path(folder) / "truth.json").read_text())["truth"]
    return {name: entry["value"] for name, entry in truth.items()}


def timed_run(specimen, out_dir):
    """One ``cartpipe run`` process: (wall seconds, peak RSS in MB from the kernel, result document)."""
    with tempfile.TemporaryFile() as stdout, tempfile.TemporaryFile() as stderr:
        started = time.perf_counter()
        process = subprocess.Popen(cartpipe_command("run", str(PIPELINE), str(specimen), "--json", "--out",
                                                    str(out_dir)), stdout=stdout, stderr=stderr, cwd=REPOSITORY)
        # wait4 rather than wait: it also returns this one child's resource usage
        _, status, usage = os.wait4(process.pid, 0)
        wall = time.perf_counter() - started
        process.returncode = os.waitstatus_to_exitcode(status)
        if process.returncode != 0:
            stderr.seek(0)
            raise RuntimeError(f"cartpipe run exited with {process.returncode}: {stderr.read().decode()[-2000:]}")
        stdout.seek(0)
        document = json.loads(stdout.read())
    return wall, usage.ru_maxrss / 1024.0, document


def table_1_rows(document):
    """(row, kernels present, seconds, peak MB over those steps) per Table 1 row, and the steps no row claims."""
    steps = document["steps"]
    claimed = {kernel for _, kernels, _ in TABLE_1 for kernel in kernels}
    rows = []
    for row, kernels, _ in TABLE_1:
        mine = [s for s in steps if s["kernel"] in kernels]
        present = sorted({s["kernel"] for s in mine}, key=kernels.index)
        rows.append((row, present, sum(s["seconds"] for s in mine),
                     max((s["peak_memory_mb"] for s in mine), default=float("nan"))))
    return rows, [s["kernel"] for s in steps if s["kernel"] not in claimed]


def verdict(met):
    return "met" if met else "NOT met"


def bench_size(say, faces, repeat, workdir):
    specimen = Path(workdir) / f"layer_{faces}"
    truth = write_specimen(specimen, faces)
    runs = []
    for attempt in range(repeat):
        runs.append((*timed_run(specimen, Path(workdir) / f"out_{faces}_{attempt}"), load_average()))
    walls = [run[0] for run in runs]
    wall, child_rss_mb, document, load = min(runs, key=lambda run: run[0])
    peak_mb = max([document["peak_memory_mb"]] + [s["peak_memory_mb"] for s in document["steps"]])
    meshes = [s["meshes"] for s in document["steps"] if s["kernel"] == "load"]
    say(f"## 2 x {faces} faces: {'; '.join(m[0] for m in meshes)}")
    say(f"specimen: cartpipe synth layer --faces {faces} {' '.join(SPECIMEN_OPTIONS)}")
    say(f"process wall, {repeat} runs (s): {' '.join(f'{w:.2f}' for w in walls)}; "
        f"the fastest is reported (load average right after it: {load})")
    say()
    rows, unclaimed = table_1_rows(document)
    steps_total = sum(s["seconds"] for s in document["steps"])
    seconds_total = document["seconds_total"]
    scale = "paper 297 kT (s)" if faces >= 250_000 else "paper 297 kT (s, 3x our size)"
    say(f"| Table 1 row | cartpipe steps | {scale} | cartpipe (s) | step peak RSS (MB) |")
    say("|---|---|---:|---:|---:|")
    for (row, kernels, seconds, peak), (_, _, paper) in zip(rows, TABLE_1):
        paper_text = "(in distance/clean)" if paper is None else f"{paper:.2f}"
        say(f"| {row} | {' + '.join(kernels) or '-'} | {paper_text} | {seconds:.3f} | {peak:.0f} |")
    if unclaimed:
        say(f"| other steps | {' + '.join(unclaimed)} | - | "
            f"{sum(s['seconds'] for s in document['steps'] if s['kernel'] in unclaimed):.3f} | - |")
    say(f"| **steps total** | all {len(document['steps'])} steps | {PAPER_TOTAL:.2f} | **{steps_total:.3f}** | - |")
    say(f"| executor overhead | result document, staging, checks | - | {seconds_total - steps_total:.3f} | - |")
    say(f"| Python start-up + imports | process wall - seconds_total | - | {wall - seconds_total:.3f} | - |")
    say(f"| **whole `cartpipe run` process** | wall time, measured outside | - | **{wall:.3f}** | "
        f"**{peak_mb:.0f}** |")
    say()
    say(f"peak RSS of the process: {peak_mb:.0f} MB (largest step peak); the document's peak_memory_mb says "
        f"{document['peak_memory_mb']:.0f} MB and wait4 ru_maxrss {child_rss_mb:.0f} MB (since the last step's reset)")
    if faces >= 250_000:
        say(f"target steps total < {TARGET_STEPS_S} s: {verdict(steps_total < TARGET_STEPS_S)} "
            f"({steps_total:.2f} s; {PAPER_TOTAL / steps_total:.1f}x faster than the paper)")
        say(f"target whole process < {TARGET_PROCESS_S} s: {verdict(wall < TARGET_PROCESS_S)} ({wall:.2f} s)")
        say(f"target peak memory < {TARGET_MEMORY_MB:.0f} MB: "
            f"{verdict(peak_mb < TARGET_MEMORY_MB)} ({peak_mb:.0f} MB; "
            "the paper: under 250 MB)")
    say()
    say("| quantity | truth | cartpipe | error |")
    say("|---|---:|---:|---:|")
    for result, truth_name in ACCURACY:
        measured = document["results"][result]
        expected = truth[truth_name]
        say(f"| {result} ({measured['unit']}) | {expected:.4f} | {measured['value']:.4f} | "
            f"{100 * (measured['value'] / expected - 1):+.3f} % |")
    counts = {name: value["value"] for name, value in document["results"].items()
              if name.startswith(("faces_trimmed", "cartilage_holes", "bone_holes"))}
    say(f"cleaning counts: {', '.join(f'{k} {v:.0f}' for k, v in counts.items())}")
    if document["warnings"]:
        say(f"warnings: {document['warnings']}")
    say()


def scaling(say, sizes, repeat, workdir):
    """One row per size: whole process, peak RSS, Table 1 rows, and the growth exponent."""
    rows = []
    for faces in sizes:
        specimen = Path(workdir) / f"layer_{faces}"
        write_specimen(specimen, faces)
        runs = [timed_run(specimen, Path(workdir) / f"out_{faces}_{attempt}") for attempt in range(repeat)]
        wall, _, document = min(runs, key=lambda run: run[0])
        peak_mb = max([document["peak_memory_mb"]] + [s["peak_memory_mb"] for s in document["steps"]])
        table, _ = table_1_rows(document)
        rows.append((faces, wall, peak_mb, {row: seconds for row, _, seconds, _ in table}, load_average()))
    names = [row for row, _, _ in TABLE_1]
    say(f"| faces per surface | whole process (s) | x previous | exponent | peak RSS (MB) | "
        f"{' | '.join(names)} | load |")
    say("|---:|---:|---:|---:|---:|" + "---:|" * len(names) + "---|")
    previous = None
    for faces, wall, peak_mb, table, load in rows:
        if previous:
            ratio = wall / previous[1]
            growth = f"{ratio:.2f} | {math.log(ratio) / math.log(faces / previous[0]):.2f}"
        else:
            growth = "- | -"
        say(f"| {faces:,} | {wall:.2f} | {growth} | {peak_mb:.0f} | "
            f"{' | '.join(f'{table[n]:.2f}' for n in names)} | {load} |")
        previous = (faces, wall)
    by_size = {faces: (wall, peak_mb) for faces, wall, peak_mb, _, _ in rows}
    if 300_000 in by_size and max(by_size) > 300_000:
        largest = max(by_size)
        ratio = by_size[largest][0] / by_size[300_000][0]
        say()
        say(f"2 x {largest:,} / 2 x 300,000: {ratio:.2f}x the time (target <= {SCALING_TARGET_RATIO}x: "
            f"{verdict(ratio <= SCALING_TARGET_RATIO)}), peak {by_size[largest][1]:.0f} MB "
            f"(target <= {SCALING_TARGET_MB:.0f} MB: {verdict(by_size[largest][1] <= SCALING_TARGET_MB)})")
    return rows


def plot_scaling(rows, path):
    """Log-log plot of the whole process time and peak RSS against the mesh size, with a linear guide."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    faces = [row[0] for row in rows]
    figure, (time_axis, memory_axis) = plt.subplots(1, 2, figsize=(9, 3.6), dpi=120)
    for axis, values, label in ((time_axis, [row[1] for row in rows], "whole process (s)"),
                                (memory_axis, [row[2] for row in rows], "peak RSS (MB)")):
        axis.loglog(faces, values, "o-", label="cartpipe volume.yaml")
        axis.loglog(faces, [values[0] * f / faces[0] for f in faces], "--", color="grey", label="linear")
        axis.set_xlabel("faces per surface")
        axis.set_ylabel(label)
        axis.grid(True, which="both", alpha=0.3)
        axis.legend()
    figure.suptitle("Volume pipeline scaling (synth layer, all artefacts, 2-core machine)")
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    plt.close(figure)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, nargs="+", default=None,
                        help="target faces per surface, one benchmark per value")
    parser.add_argument("--repeat", type=int, default=None, help="runs per size (the fastest counts)")
    parser.add_argument("--scaling", action="store_true",
                        help="the scaling table and log-log plot from 75 k to 1.2 M faces per surface")
    args = parser.parse_args()
    say = Report()
    if args.scaling:
        say("bench_volume --scaling: `cartpipe run pipelines/volume.yaml` as a subprocess, by mesh size")
        say(f"machine: {platform.platform()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
            f"load average before: {load_average()}")
        say()
        with tempfile.TemporaryDirectory() as workdir:
            rows = scaling(say, args.faces or SCALING_SIZES, args.repeat or 1, workdir)
        plot_scaling(rows, SCALING_PLOT)
        say(f"plot: {SCALING_PLOT.relative_to(REPOSITORY)}; load average after: {load_average()}")
        say.save(SCALING_RESULTS)
        return
    args.faces = args.faces or [300_000, 100_000]
    args.repeat = args.repeat or 3
    say = Report()
    say("bench_volume: Grabner et al. 2007 Table 1, `cartpipe run pipelines/volume.yaml` as a subprocess")
    say(f"machine: {platform.platform()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
        f"load average before: {load_average()}")
    say()
    with tempfile.TemporaryDirectory() as workdir:
        for faces in args.faces:
            bench_size(say, faces, args.repeat, workdir)
    say(f"load average after: {load_average()}")
    say.save(RESULTS)


if __name__ == "__main__":
    main()
