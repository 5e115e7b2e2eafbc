"""How well ``cartpipe precision`` recovers known noise, and how long a Type II study takes.

Part 1 repeats the whole study (accuracy, Type I, Type II on bone and cartilage with
both deviation methods) on synthetic re-scans for several seeds and prints each
estimate divided by the value it should recover. Part 2 times ``type2`` (N = 6 scans,
15 pairs) against the mesh size.

Run by hand: ``python benchmarks/bench_precision.py`` (writes benchmarks/results/precision.txt).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cartpipe.apps.cli import main
from cartpipe.apps.precision_synth import RescanOptions, make_rescans
from cartpipe.stats.precision_stats import coverage_factor

RESULTS = Path(__file__).resolve().parent / "results" / "precision.txt"
NOISE_MM, DIGITISING_MM = 0.05, 0.02


def precision(*args):
    with contextlib.redirect_stdout(io.StringIO()):
        code = main(["precision", *map(str, args)])
    if code != 0:
        raise RuntimeError(f"cartpipe precision {args[0]} exited {code}")


COMBINATIONS = (("bone", "ray"), ("cartilage", "ray"), ("bone", "closest"), ("cartilage", "closest"))


def study(folder, options, out, combinations=COMBINATIONS):
    """Run every study on a rescans folder; returns the results and the type2 run times."""
    scans = [folder / f"scan_{k:02d}" for k in range(1, options.scans + 1)]
    targets = [s / "targets.csv" for s in scans]
    precision("accuracy", *[x for t in targets for x in ("--measured", t)], "--calibrated", folder / "calibrated.csv",
              "--out", out)
    precision("type1", "--sets", *sorted((folder / "type1").glob("*.csv")), "--out", out)
    seconds = {}
    for surface, method in combinations:
        started = time.perf_counter()
        precision("type2", "--scans", *[s / f"{surface}.ply" for s in scans], "--targets", *targets,
                  "--method", method, "--label", f"{surface}-{method}", "--out", out)
        seconds[surface, method] = time.perf_counter() - started
    names = ["accuracy", "type1"] + [f"type2-{s}-{m}" for s, m in combinations]
    return {name: json.loads((out / f"{name}.json").read_text())["results"] for name in names}, seconds


def recovery(lines, seeds=range(10)):
    options = dict(scans=6, faces=3000, noise_mm=NOISE_MM, digitising_noise_mm=DIGITISING_MM, targets=40)
    dof = options["scans"] * (options["targets"] - 1)
    ratios = {"accuracy U / (t sigma_d)": [], "type1 index / sigma_d": []}
    for surface, method in COMBINATIONS:
        ratios[f"node index / sigma ({surface}, {method})"] = []
    for method in ("ray", "closest"):
        ratios[f"paper normal index / sigma ({method})"] = []
        ratios[f"paper normal / (sigma sqrt((1 + g) / 2)) ({method})"] = []
    for seed in seeds:
        with tempfile.TemporaryDirectory() as tmp:
            folder, out = Path(tmp) / "rescans", Path(tmp) / "out"
            rescan_options = RescanOptions(seed=seed, **options)
            make_rescans(rescan_options, folder)
            results, _ = study(folder, rescan_options, out)
        u = np.array(list(results["accuracy"]["uncertainty"]["value"].values()))
        ratios["accuracy U / (t sigma_d)"] += list(u / (coverage_factor(dof) * DIGITISING_MM))
        ratios["type1 index / sigma_d"] += list(np.array(list(results["type1"]["precision_index"]["value"].values()))
                                                / DIGITISING_MM)
        for surface, method in COMBINATIONS:
            r = results[f"type2-{surface}-{method}"]
            ratios[f"node index / sigma ({surface}, {method})"].append(r["node_precision_index"]["value"] / NOISE_MM)
            g = r["node_fit"]["mean_corner_weight_square"]
            normal = r["precision_index"]["value"]["normal"]
            ratios[f"paper normal index / sigma ({method})"].append(normal / NOISE_MM)
            ratios[f"paper normal / (sigma sqrt((1 + g) / 2)) ({method})"].append(
                normal / (NOISE_MM * np.sqrt((1 + g) / 2)))
    lines.append(f"Recovery over {len(seeds)} seeds (6 scans x 3000 faces, 40 targets, vertex noise {NOISE_MM} mm, "
                 f"target noise {DIGITISING_MM} mm; accuracy and type1: one value per direction)")
    lines.append(f"{'estimate / truth':<56} {'n':>4} {'mean':>7} {'sd':>7} {'min':>7} {'max':>7}")
    for name, values in ratios.items():
        v = np.array(values)
        lines.append(f"{name:<56} {len(v):>4} {v.mean():7.3f} {v.std(ddof=1):7.3f} {v.min():7.3f} {v.max():7.3f}")


def timing(lines, sizes=(4000, 40000, 200000)):
    lines.append("")
    lines.append("type2 run time of the bone scans, 6 scans (15 pairs), with reading, target alignment and writing")
    lines.append(f"{'faces/scan':>10} {'vertices/scan':>13} {'ray s':>7} {'closest s':>9}")
    for faces in sizes:
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp) / "rescans"
            options = RescanOptions(scans=6, faces=faces, seed=1)
            make_rescans(options, folder)
            meshes = json.loads((folder / "scan_01" / "truth.json").read_text())["meshes"]
            _, seconds = study(folder, options, Path(tmp) / "out", COMBINATIONS[::2])
        lines.append(f"{faces:>10} {meshes['bone']['vertices']:>13} {seconds['bone', 'ray']:7.2f} "
                     f"{seconds['bone', 'closest']:9.2f}")


def run():
    lines = [f"bench_precision ({time.strftime('%Y-%m-%d %H:%M')}, load average at start "
             f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}, {os.cpu_count()} cores)", ""]
    recovery(lines)
    timing(lines)
    lines.append(f"\nload average at end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(text)


if __name__ == "__main__":
    sys.exit(run())
