"""Contact area (Grabner et al. 2007, 3.8) on synthetic contact pairs: speed up to 2 x 300k faces, accuracy.

Run by hand from the repository root::

    python benchmarks/bench_contact.py [--faces 75000 300000] [--repeat 3] [--no-accuracy]

Prints, per pair size, the time of each stage of the ``contact`` kernel (best of
``--repeat`` runs, seconds), the whole kernel again while another process keeps one core
busy, the contact step's seconds in ``--repeat`` runs of ``cartpipe run
pipelines/contact.yaml`` (first call in a fresh process), and the contact area against
the analytic truth; then the
accuracy tables of docs/methods/contact.md: convergence of the clipped and the
per-triangle area with the mesh spacing, the effect of scan noise, and the paper's
Table 3 (contact fraction against denoising passes). Writes everything to
``benchmarks/results/contact.txt``. The machine is shared: the
load average is printed with the figures; rerun when it is low. The paper reports
0.63 s for its contact stage on a 2.13 GHz Core 2 (Table 1, smaller meshes).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import Report, best_of, cartpipe_command  # benchmarks/ is on sys.path when run as a script

from cartpipe.context import KernelContext
from cartpipe.meshio import read_mesh
from cartpipe.apps.synth import SpecimenParams, generate_specimen, load_truth
from cartpipe.values import Mesh
from cartpipe.geometry.closest_point import TriangleMeshIndex
from cartpipe.geometry.topology import edge_report
from cartpipe.geometry.contact import OpposingSurface, measure_contact
from cartpipe.kernels.contact import contact
from cartpipe.kernels.denoise import denoise
from cartpipe.geometry.closest_point import closest_on_boundary

RESULTS = Path(__file__).resolve().parent / "results" / "contact.txt"
PIPELINE = Path(__file__).resolve().parents[1] / "pipelines" / "contact.yaml"


def stage_rows(a, b, repeat):
    """(stage, seconds) of one A-against-B contact, split as the kernel runs it."""
    rows = []
    t, edges = best_of(repeat, lambda: edge_report(b.faces))
    rows.append(("edge facts of B (border, winding; integer keys)", t))
    t, _ = best_of(repeat, lambda: TriangleMeshIndex(b.vertices, b.faces)._face_search)
    rows.append(("  fcpw BVH over B built (TriangleMeshIndex's face search)", t))
    t, surface = best_of(repeat, lambda: OpposingSurface(b.vertices, b.faces, edges))
    rows.append(("B prepared (OpposingSurface; its indices are built at first query)", t))
    t, found = best_of(repeat, lambda: TriangleMeshIndex(b.vertices, b.faces).exact(a.vertices,
                                                                                   with_nearest_vertex=False))
    rows.append(("  closest points of A's vertices on B (fcpw BVH over B built, then queried)", t))
    t, _ = best_of(repeat, lambda: closest_on_boundary(surface.faces, len(surface.vertices), found.face,
                                                         found.barycentric))
    rows.append(("  closest point on B's border? (distance.closest_on_boundary)", t))
    results = [measure_contact(a.vertices, a.faces, surface) for _ in range(repeat)]
    for stage in ("signed_gap", "classify_and_clip"):
        rows.append((f"measure_contact: {stage} (B's indices built)", min(r.seconds[stage] for r in results)))
    t_tri = min(measure_contact(a.vertices, a.faces, surface, method="triangle").seconds["classify_and_clip"]
                for _ in range(repeat))
    rows.append(("measure_contact: classify, per-triangle rule (paper)", t_tri))
    ctx = KernelContext(step="bench", pipeline_dir=Path("."), quiet=True)
    params = {p.name: p.default for p in contact.kernel_spec.params}
    # Every run gets fresh meshes, as the pipeline hands them over: the kernel caches facts on its inputs.
    t_kernel, pushed = best_of(repeat, lambda: contact(ctx, *as_loaded(a, b), **params))
    rows.append(("contact kernel, everything (A against B)", t_kernel))
    with one_core_busy():
        t_busy, _ = best_of(repeat, lambda: contact(ctx, *as_loaded(a, b), **params))
    rows.append(("contact kernel, another process keeping one core busy", t_busy))
    return rows, pushed


def as_loaded(*meshes):
    """New meshes with the facts that pipelines/contact.yaml's load, largest_component and denoise steps leave.

    ``load`` also computes the face areas, but its mesh is re-made with the (scaled) vertices,
    which keeps only the facts of the faces alone: the components and, from denoise, the
    boundary vertices (with the edge table and report under them).
    """
    fresh = [Mesh.from_arrays(m.vertices, m.faces, label=m.label) for m in meshes]
    for mesh in fresh:
        mesh.face_labels, mesh.boundary_vertex_mask
    return fresh


@contextlib.contextmanager
def one_core_busy():
    """A second process spinning on one core for the duration (the machine is shared)."""
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.5)
        yield
    finally:
        spinner.kill()
        spinner.wait()


def pipeline_runs(folder, runs):
    """Seconds of the contact step, and wall and CPU seconds of the whole ``cartpipe run pipelines/contact.yaml``."""
    rows = []
    for run in range(runs):
        out = Path(folder) / f"run{run}"
        started, used = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run(cartpipe_command("run", str(PIPELINE), str(Path(folder) / "surface_a.ply"),
                                        str(Path(folder) / "surface_b.ply"), "--out", str(out), "--json"),
                       check=True, capture_output=True)
        wall = time.perf_counter() - started
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - used.ru_utime) + (after.ru_stime - used.ru_stime)
        steps = json.loads((out / "results.json").read_text())["steps"]
        rows.append((next(step["seconds"] for step in steps if step["kernel"] == "contact"), wall, cpu))
    return rows


def specimen(folder, **options):
    generate_specimen(SpecimenParams.create("contact", **options), folder)
    truth = load_truth(folder)
    return truth, *(Mesh.from_arrays(*read_mesh(Path(folder) / f"{name}.ply"), label=name)
                    for name in ("surface_a", "surface_b"))


def relative_error(area, truth_area):
    return 100.0 * (area / truth_area - 1.0)


def convergence_table(say, seeds=(0, 1, 2), faces=(2500, 10000, 40000, 160000)):
    say("convergence (eps1 0.01, eps2 1 mm): |error| in % of the true contact area; the mesh spacing halves "
        "from column to column")
    say(f"{'method':<10} {'seed':>4} " + " ".join(f"{n:>10}" for n in faces) + "   ratios (error(h) / error(h/2))")
    for seed in seeds:
        errors = {"clip": [], "triangle": []}
        for n in faces:
            with tempfile.TemporaryDirectory() as folder:
                truth, a, b = specimen(folder, faces=n, seed=seed)
            surface = OpposingSurface(b.vertices, b.faces)
            for method in errors:
                area = measure_contact(a.vertices, a.faces, surface, method=method).region.area
                errors[method].append(abs(relative_error(area, truth["contact_area"])))
        for method, values in errors.items():
            ratios = [values[i] / values[i + 1] for i in range(len(values) - 1)]
            say(f"{method:<10} {seed:>4} " + " ".join(f"{v:10.4f}" for v in values) + "   "
                + " ".join(f"{r:5.1f}" for r in ratios))


def noise_table(say, rows=((5000, 0.0), (20000, 0.0), (80000, 0.0), (8000, 0.01), (20000, 0.01),
                           (20000, 0.02), (20000, 0.03))):
    eps = ((0.01, 1.0), (0.2, 1.0), (0.5, 0.1))
    say("accuracy: error of contact_area in % of the truth (seed 4), and of A's total area (roughness)")
    say(f"{'faces':>7} {'noise mm':>8} " + " ".join(f"{f'eps {e1:g}/{e2:g}':>13}" for e1, e2 in eps)
        + f" {'A area':>8} {'fraction pp':>11}")
    for n, noise in rows:
        with tempfile.TemporaryDirectory() as folder:
            truth, a, b = specimen(folder, faces=n, seed=4, noise_mm=noise)
        surface = OpposingSurface(b.vertices, b.faces)
        errors = []
        for eps1, eps2 in eps:
            region = measure_contact(a.vertices, a.faces, surface, eps1=eps1, eps2=eps2).region
            errors.append(relative_error(region.area, truth.contact_truth(eps1, eps2)["contact_area"]))
        fraction = 100.0 * measure_contact(a.vertices, a.faces, surface).region.area / a.to_trimesh().area
        area_error = relative_error(a.to_trimesh().area, truth["surface_a_area"])
        say(f"{n:>7} {noise:>8.2f} " + " ".join(f"{e:+13.3f}" for e in errors)
            + f" {area_error:+8.3f} {fraction - truth['contact_fraction']:+11.3f}")


def table3(say, faces=20000, noise=0.02, iterations=(0, 1, 2, 3, 4, 5, 7, 10)):
    with tempfile.TemporaryDirectory() as folder:
        truth, a, b = specimen(folder, faces=faces, seed=6, noise_mm=noise)
    ctx = KernelContext(step="bench", pipeline_dir=Path("."), quiet=True)
    fractions = []
    for count in iterations:
        smoothed = [denoise(ctx, m, iterations=count, sigma_c_mm=0.0, sigma_s_mm=0.03, preserve_volume=False)[0]
                    for m in (a, b)]
        region = measure_contact(smoothed[0].vertices, smoothed[0].faces,
                                 OpposingSurface(smoothed[1].vertices, smoothed[1].faces)).region
        fractions.append(100.0 * region.area / smoothed[0].to_trimesh().area)
    say(f"Table 3 (Grabner): contact fraction (% of A) after denoising passes, {faces} faces, noise {noise} mm, "
        f"truth {truth['contact_fraction']:.2f} %")
    say("passes            " + " ".join(f"{c:>6}" for c in iterations))
    say("contact fraction  " + " ".join(f"{f:6.2f}" for f in fractions))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, nargs="+", default=[75_000, 300_000])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-accuracy", action="store_true", help="timings only")
    args = parser.parse_args()
    say = Report()

    say(f"bench_contact: synthetic contact pairs (cartpipe synth contact), {args.repeat} runs, best time")
    say(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for faces in args.faces:
        with tempfile.TemporaryDirectory() as folder:
            truth, a, b = specimen(folder, faces=faces, seed=0)
            in_pipeline = pipeline_runs(folder, args.repeat)
        say()
        say(f"pair: A {a.n_faces} faces ({a.n_vertices} vertices), B {b.n_faces} faces")
        say(f"{'stage':<62} {'seconds':>8}")
        rows, pushed = stage_rows(a, b, args.repeat)
        for name, seconds in rows:
            say(f"{name:<62} {seconds:8.3f}")
        area = pushed[2]
        say(f"contact_area {area:.4f} mm^2, truth {truth['contact_area']:.4f} mm^2 "
            f"({relative_error(area, truth['contact_area']):+.4f} %); contact_fraction {pushed[3]:.4f} %, "
            f"truth {truth['contact_fraction']:.4f} %")
        say(f"cartpipe run pipelines/contact.yaml, {args.repeat} runs: contact step "
            + ", ".join(f"{step:.3f}" for step, _, _ in in_pipeline) + " s (first call in the process); whole process "
            + ", ".join(f"{wall:.2f}" for _, wall, _ in in_pipeline) + " s wall, "
            + ", ".join(f"{cpu:.2f}" for _, _, cpu in in_pipeline) + " s CPU (user + sys)")
    say()
    say(f"load average after the timings: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if not args.no_accuracy:
        for table in (convergence_table, noise_table, table3):
            say()
            table(say)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    say.save(RESULTS)


if __name__ == "__main__":
    main()
