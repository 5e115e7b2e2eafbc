"""Timings of trimming, stitching and mean thickness on synthetic layers (run by hand).

    python benchmarks/bench_trim_stitch.py [--faces 100000 300000] [--specimens overhang scan] [--repeat 3]

For each size and specimen (``SPECIMENS``: a ``cartpipe synth layer`` with a 1.5 mm bone
overhang; and issue #4's scan, the same with a 2.5 mm tissue flap at the rim and noise,
without the holes and fragments that other steps remove): exact distances (timed, but another kernel's cost), then
``trim_correspondence``, ``stitch`` (with its manifold3d and edge checks timed apart),
``volume`` and ``mean_thickness``; best of ``--repeat`` runs, with the errors against the
truth. The scan's areas are expected below the truth by the cartilage hidden under the
flap (0.3 mm of the rim) and above it by the noise (+1 % at 100k faces, +2.8 % at 300k).
Also Algorithm 1 alone on two 20k-vertex borders. Writes the table to
``benchmarks/results/trim_stitch.txt``.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
from pathlib import Path

import numpy as np

from _common import best_of  # benchmarks/ is on sys.path when run as a script
from cartpipe.context import KernelContext
from cartpipe.meshio import read_mesh
from cartpipe.apps.synth import SpecimenParams, generate_specimen, load_truth
from cartpipe.values import Mesh, Scalar
from cartpipe.geometry.topology import edge_report
from cartpipe.kernels.distance import distance
from cartpipe.kernels.mean_thickness import mean_thickness
from cartpipe.geometry.stitching import manifold_status, recursive_stitch
from cartpipe.kernels.stitch import stitch
from cartpipe.kernels.trim_correspondence import trim_correspondence_kernel
from cartpipe.kernels.volume import volume

RESULTS = Path(__file__).resolve().parent / "results" / "trim_stitch.txt"
SPECIMENS = {
    "overhang": dict(overhang_mm=1.5, seed=5),
    "scan": dict(overhang_mm=1.5, tissue_mm=2.5, noise_mm=0.01, seed=7),
}


def load_specimen(folder):
    meshes = []
    for name in ("cartilage", "bone"):
        vertices, faces = read_mesh(folder / f"{name}.ply")
        meshes.append(Mesh.from_arrays(vertices, faces, label=name))
    return meshes


def bench_size(faces, specimen, repeat, workdir):
    folder = generate_specimen(SpecimenParams.create("layer", faces=faces, **SPECIMENS[specimen]),
                               workdir / f"layer-{specimen}-{faces}")
    truth = load_truth(folder)
    ctx = KernelContext(step="bench", pipeline_dir=workdir, quiet=True)
    cartilage, bone = load_specimen(folder)
    t_distance, measured = best_of(1, lambda: distance(ctx, cartilage, bone, method="exact", both=True))
    defaults = {param.name: param.default for param in trim_correspondence_kernel.kernel_spec.params}
    t_trim, trimmed = best_of(repeat, lambda: trim_correspondence_kernel(ctx, *measured, **defaults))
    t_stitch, stitched = best_of(repeat, lambda: stitch(ctx, *trimmed[:2]))
    closed, cartilage_area, bone_area = stitched
    t_edges, _ = best_of(repeat, lambda: edge_report(closed.faces))
    t_manifold, _ = best_of(repeat, lambda: manifold_status(closed.vertices, closed.faces))
    t_volume, enclosed = best_of(repeat, lambda: volume(ctx, closed))
    scalars = (Scalar("volume", enclosed, "mm^3"), Scalar("cartilage_area", cartilage_area, "mm^2"),
               Scalar("bone_area", bone_area, "mm^2"))
    t_thickness, thickness = best_of(repeat, lambda: mean_thickness(ctx, *scalars))
    errors = {name: 100 * (value / truth[key] - 1) for name, key, value in (
        ("V", "cartilage_volume", enclosed), ("A1", "cartilage_area", cartilage_area),
        ("A2", "bone_area", bone_area), ("d", "mean_thickness_2v", thickness))}
    return {
        "specimen": specimen,
        "faces": f"{cartilage.n_faces} + {bone.n_faces}",
        "distance": t_distance, "trim": t_trim, "stitch": t_stitch, "  of which manifold3d": t_manifold,
        "  of which edge_report": t_edges, "volume": t_volume, "mean_thickness": t_thickness,
        "trim+stitch+volume+mean": t_trim + t_stitch + t_volume + t_thickness,
        "errors %": "  ".join(f"{k} {v:+.3f}" for k, v in errors.items()),
    }


def bench_algorithm_1(repeat):
    angle = np.linspace(0, 2 * np.pi, 20000, endpoint=False)
    top = np.c_[10 * np.cos(angle), 10 * np.sin(angle), np.ones_like(angle)]
    bottom = np.c_[10.5 * np.cos(angle + 1e-4), 10.5 * np.sin(angle + 1e-4), np.zeros_like(angle)]
    seconds, _ = best_of(repeat, lambda: recursive_stitch(top, bottom))
    return seconds


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, nargs="+", default=[100_000, 300_000])
    parser.add_argument("--specimens", nargs="+", choices=sorted(SPECIMENS), default=list(SPECIMENS))
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        columns = [bench_size(faces, specimen, args.repeat, Path(tmp))
                   for faces in args.faces for specimen in args.specimens]
    lines = [
        f"trim_correspondence / stitch / mean_thickness, best of {args.repeat} (seconds)",
        f"machine: {platform.machine()}, {os.cpu_count()} CPUs, python {platform.python_version()}, "
        f"load average before/after: {LOAD_BEFORE} / {' '.join(f'{x:.2f}' for x in os.getloadavg())}",
        "specimens: cartpipe synth layer --overhang 1.5 --seed 5 (overhang); --overhang 1.5 --tissue 2.5 "
        "--noise 0.01 --seed 7 (scan); faces per surface as given",
        "",
    ]
    width = max(len(k) for k in columns[0])
    for key in columns[0]:
        cells = [c[key] if isinstance(c[key], str) else f"{c[key]:.3f}" for c in columns]
        lines.append(f"{key:<{width}}  " + "  |  ".join(f"{cell:>14}" for cell in cells))
    lines += ["", f"Algorithm 1 alone, two 20k-vertex borders: {bench_algorithm_1(args.repeat):.3f} s"]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(text)


LOAD_BEFORE = " ".join(f"{x:.2f}" for x in os.getloadavg())

if __name__ == "__main__":
    main()
