"""Benchmark of the scan-cleaning kernels ``fill_holes`` and ``denoise`` against synthetic truth.

Run by hand (not collected by pytest)::

    python benchmarks/bench_clean.py            # prints the tables, writes benchmarks/results/clean.txt

1. fill_holes on a 300k-face ``layer`` cartilage scan with 20 holes: time, error of
   the patches to the analytic surface, triangle quality, area against the truth.
2. The same holes closed by pymeshlab's ``meshing_close_holes`` (ear cutting; on
   the 20k-face scan also with its refinement, which takes minutes at 300k faces),
   measured the same way: error at the centroid and edge midpoints of every patch
   triangle, smallest angle, share of angles under 30 degrees, largest area / A.
3. denoise: 5 passes on a 300k-face noisy scan (time, RMS error before and after).
4. The shape of Grabner et al. 2007, Table 2: 0 to 5 passes on both surfaces of a
   noisy layer at the paper's vertex spacing (0.18 mm), stitched and measured by
   ``pipelines/denoise-study.yaml``: denoise time, area change and change of the
   closed volume, plus the same with ``preserve_volume``.
5. The shape of Table 3: contact area (% of surface A) of a noisy ``contact``
   specimen after 0 to 10 passes on both surfaces.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pymeshlab
import trimesh
from scipy.spatial import cKDTree

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cartpipe.context import KernelContext  # noqa: E402
from cartpipe.executor import run_pipeline  # noqa: E402
from cartpipe.pipeline import load_pipeline  # noqa: E402
from cartpipe.registry import default_registry  # noqa: E402
from cartpipe.apps.synth import SpecimenParams, generate_specimen, load_truth  # noqa: E402
from cartpipe.values import Mesh  # noqa: E402
from cartpipe.geometry.boundary import boundary_loops
from cartpipe.geometry.areas import triangle_areas
from cartpipe.kernels.contact import contact
from cartpipe.geometry.vertex_geometry import mean_edge_length
from cartpipe.geometry.denoise import bilateral_denoise, neighbour_pairs  # noqa: E402
from cartpipe.geometry.topology import boundary_vertex_mask as border_vertex_mask  # noqa: E402
from cartpipe.geometry.hole_filling import fill_holes  # noqa: E402
from cartpipe.geometry.hole_filling.polygons import triangle_min_angles  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "clean.txt"
HOLE_RADII_MM = (1.0, 3.0)
REPEATS = 3
# Points on each patch triangle where the distance to the true surface is measured:
# the centroid and the three edge midpoints (barycentric coordinates).
SAMPLE_WEIGHTS = np.array([[1 / 3, 1 / 3, 1 / 3], [0.5, 0.5, 0], [0, 0.5, 0.5], [0.5, 0, 0.5]])


def best_time(function, repeats=REPEATS):
    """(smallest wall time of ``repeats`` calls, last result)."""
    best, result = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return best, result


def load_surface(truth, which):
    mesh = trimesh.load(truth.path(which), process=False)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def patch_quality(truth, vertices, patch_faces, border_area):
    """Error to the true cartilage surface (area-weighted RMS over sample points) and triangle quality.

    ``border_area`` holds, per patch face, A of its hole (mean area of the triangles
    on the hole's border), so ``max_area_ratio`` is the paper's "2A" limit test.
    """
    corners = vertices[patch_faces]
    samples = np.einsum("sk,fkd->fsd", SAMPLE_WEIGHTS, corners).reshape(-1, 3)
    distance = truth.distance_to_true_surface(samples, "cartilage").reshape(len(patch_faces), -1)
    areas = triangle_areas(vertices, patch_faces)
    angles = triangle_min_angles(vertices, patch_faces)
    return {
        "rms_mm": float(np.sqrt(np.sum(areas[:, None] * distance**2) / (areas.sum() * distance.shape[1]))),
        "max_mm": float(np.abs(distance).max()),
        "min_angle": float(angles.min()),
        "below_30": 100.0 * float(np.mean(angles < 30.0)),
        "max_area_ratio": float(np.max(areas / border_area)),
        "triangles": len(patch_faces),
    }


def close_with_pymeshlab(vertices, faces, max_hole_edges, refine_edge_mm=None):
    """pymeshlab meshing_close_holes on every loop up to ``max_hole_edges``; -> (V, F, new-face mask)."""
    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(vertex_matrix=vertices, face_matrix=faces))
    options = {"maxholesize": max_hole_edges, "newfaceselected": True, "selfintersection": True}
    if refine_edge_mm is not None:
        options.update(refinehole=True, refineholeedgelen=pymeshlab.PureValue(refine_edge_mm))
    meshes.meshing_close_holes(**options)
    out = meshes.current_mesh()
    return out.vertex_matrix(), out.face_matrix(), out.face_selection_array()


def fill_comparison(folder, lines, refine_too):
    truth = load_truth(folder)
    vertices, faces = load_surface(truth, "cartilage")
    seconds, result = best_time(lambda: fill_holes(vertices, faces))
    in_patch = result.face_hole >= 0
    ours_faces = result.faces[in_patch]
    ours_centres = result.vertices[ours_faces].mean(axis=1)
    hole_area = np.array([h["border_triangle_area_mm2"] for h in result.holes])
    new_vertex_error = truth.distance_to_true_surface(result.vertices[len(vertices):], "cartilage")
    area_error = 100.0 * (triangle_areas(result.vertices, result.faces).sum() / truth["cartilage_area"] - 1.0)
    lines.append(f"surface: {len(faces)} faces, {len(result.holes)} holes ({HOLE_RADII_MM[0]:g}-"
                 f"{HOLE_RADII_MM[1]:g} mm radius), mean edge {mean_edge_length(vertices, faces):.3f} mm")
    lines.append(f"fill_holes: {seconds:.3f} s (best of {REPEATS}); "
                 f"{sum(h['method'] != 'plane-fit' for h in result.holes)} fallback; new-vertex RMS to the true "
                 f"surface {np.sqrt(np.mean(new_vertex_error**2)):.2e} mm; filled area vs truth {area_error:+.4f} %; "
                 f"boundary loops after: {len(boundary_loops(result.faces))}")

    def border_area_of(patch_vertices, patch_faces):
        # Each face gets A of the hole whose cartpipe patch is nearest (same holes, same A).
        nearest = cKDTree(ours_centres).query(patch_vertices[patch_faces].mean(axis=1))[1]
        return hole_area[result.face_hole[in_patch][nearest]]

    hole_edges = max(h["boundary_edges"] for h in result.holes) + 1
    edge = mean_edge_length(vertices, faces)
    rows = [("cartpipe fill_holes", seconds,
             patch_quality(truth, result.vertices, ours_faces, border_area_of(result.vertices, ours_faces)))]
    variants = [("pymeshlab close_holes", None, REPEATS)]
    if refine_too:
        variants.append(("pymeshlab close_holes+refine", edge, 1))
    for label, refine, repeats in variants:
        seconds_pml, (v, f, selected) = best_time(
            lambda refine=refine: close_with_pymeshlab(vertices, faces, hole_edges, refine), repeats=repeats)
        rows.append((label, seconds_pml, patch_quality(truth, v, f[selected], border_area_of(v, f[selected]))))
    lines.append("")
    lines.append(f"{'method':30s} {'time s':>8s} {'tris':>6s} {'RMS mm':>9s} {'max mm':>9s} {'min ang':>8s} "
                 f"{'% <30deg':>9s} {'max A/A_hole':>12s}")
    for label, secs, q in rows:
        lines.append(f"{label:30s} {secs:8.3f} {q['triangles']:6d} {q['rms_mm']:9.2e} {q['max_mm']:9.2e} "
                     f"{q['min_angle']:8.2f} {q['below_30']:9.2f} {q['max_area_ratio']:12.2f}")


def denoise_speed(folder, lines):
    truth = load_truth(folder)
    vertices, faces = load_surface(truth, "cartilage")
    sigma_c = mean_edge_length(vertices, faces)
    fixed = border_vertex_mask(faces, len(vertices))
    before = truth.distance_to_true_surface(vertices, "cartilage")

    def run():
        pairs = neighbour_pairs(vertices, 2.0 * sigma_c)
        return pairs, bilateral_denoise(vertices, faces, sigma_c=sigma_c, sigma_s=0.03, iterations=5,
                                        fixed=fixed, pairs=pairs)

    seconds, (pairs, denoised) = best_time(run)
    search, _ = best_time(lambda: neighbour_pairs(vertices, 2.0 * sigma_c))
    after = truth.distance_to_true_surface(denoised, "cartilage")
    lines.append(f"denoise, 5 passes on {len(faces)} faces ({2 * len(pairs) / len(vertices):.1f} neighbours per "
                 f"vertex, sigma_c {sigma_c:.3f} mm, sigma_s 0.03 mm): {seconds:.3f} s (best of {REPEATS}; "
                 f"neighbour search {search:.3f} s of it)")
    lines.append(f"RMS to the true surface: {np.sqrt(np.mean(before**2)):.4f} -> {np.sqrt(np.mean(after**2)):.4f} mm")


def table_2(folder, lines, preserve_volume):
    truth = load_truth(folder)
    pipeline = load_pipeline(REPO / "pipelines" / "denoise-study.yaml")
    registry = default_registry()
    bindings = {"cartilage": folder / "cartilage.ply", "bone": folder / "bone.ply"}
    rows = []
    for iterations in range(6):
        seconds = float("inf")
        for _ in range(REPEATS):  # the results are deterministic; keep the fastest denoise time
            document = run_pipeline(pipeline, registry, bindings, quiet=True,
                                    overrides={"iterations": iterations, "preserve_volume": preserve_volume})
            seconds = min(seconds, sum(step["seconds"] for step in document["steps"] if step["kernel"] == "denoise"))
        results = {name: value["value"] for name, value in document["results"].items()}
        rows.append((iterations, seconds, results["cartilage_area"], results["volume"]))
    area0, volume0 = rows[0][2], rows[0][3]
    lines.append(f"denoise s: both surfaces (best of {REPEATS}); area: the stitched cartilage surface; "
                 f"volume: the stitched closed surface")
    lines.append(f"{'passes':>6s} {'denoise s':>10s} {'area %':>8s} {'volume %':>9s} {'area vs truth %':>16s} "
                 f"{'volume vs truth %':>18s}")
    for iterations, seconds, area, volume in rows:
        lines.append(f"{iterations:6d} {seconds:10.3f} {100 * (area / area0 - 1):+8.3f} {100 * (volume / volume0 - 1):+9.3f} "
                     f"{100 * (area / truth['cartilage_area'] - 1):+16.3f} "
                     f"{100 * (volume / truth['cartilage_volume'] - 1):+18.3f}")


def table_3(folder, lines):
    """Contact area (% of A's area) after 0..10 passes on both surfaces, as Grabner's Table 3."""
    truth = load_truth(folder)
    surfaces = {}
    for which in ("surface_a", "surface_b"):
        vertices, faces = load_surface(truth, which)
        surfaces[which] = (vertices, faces, border_vertex_mask(faces, len(vertices)),
                           mean_edge_length(vertices, faces))
    defaults = {p.name: p.default for p in contact.kernel_spec.params}
    lines.append(f"true contact fraction {truth['contact_fraction']:.3f} % of A (eps1 0.01 mm, eps2 1 mm)")
    lines.append(f"{'passes':>6s} {'contact % of A':>15s} {'contact mm^2':>13s} {'A area mm^2':>12s}")
    for iterations in (0, 1, 2, 3, 4, 5, 7, 10):
        meshes = []
        for which, (vertices, faces, fixed, sigma_c) in surfaces.items():
            denoised = bilateral_denoise(vertices, faces, sigma_c=sigma_c, sigma_s=0.03, iterations=iterations,
                                         fixed=fixed)
            meshes.append(Mesh.from_arrays(denoised, faces, label=which))
        ctx = KernelContext(step="table 3", pipeline_dir=REPO, quiet=True)
        pushed = contact(ctx, *meshes, **defaults)
        area, fraction = pushed[2], pushed[3]
        lines.append(f"{iterations:6d} {fraction:15.3f} {area:13.3f} {100 * area / fraction:12.3f}")


def main():
    threads = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    lines = [f"cartpipe scan-cleaning benchmark, {time.strftime('%Y-%m-%d %H:%M')}; "
             f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (2 cores, shared); "
             f"OPENBLAS_NUM_THREADS={threads}"]
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)

        def specimen(name, kind="layer", **options):
            return generate_specimen(SpecimenParams.create(kind, **options), scratch / name)

        lines += ["", "== fill_holes, 300k faces, 20 holes =="]
        fill_comparison(specimen("holes300k", faces=300_000, holes=20, hole_radius_range_mm=HOLE_RADII_MM, seed=2),
                        lines, refine_too=False)
        lines += ["", "== fill_holes vs pymeshlab, 20k faces, 8 holes =="]
        fill_comparison(specimen("holes20k", faces=20_000, holes=8, hole_radius_range_mm=HOLE_RADII_MM, seed=1),
                        lines, refine_too=True)
        lines += ["", "== denoise speed, 300k faces, noise 0.02 mm =="]
        denoise_speed(specimen("noise300k", faces=300_000, noise_mm=0.02, seed=3), lines)
        paper = specimen("paper", faces=75_000, noise_mm=0.02, holes=4, hole_radius_range_mm=HOLE_RADII_MM, seed=5)
        for preserve in (False, True):
            lines += ["", f"== Grabner Table 2 shape: layer at 0.18 mm spacing, noise 0.02 mm, holes filled, "
                          f"stitched; preserve_volume={str(preserve).lower()} =="]
            table_2(paper, lines, preserve)
        lines += ["", "== Grabner Table 3 shape: contact specimen at ~0.18 mm spacing, noise 0.02 mm =="]
        table_3(specimen("contact", kind="contact", faces=40_000, noise_mm=0.02, seed=6), lines)
    lines += ["", f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}"]
    text = "\n".join(lines) + "\n"
    print(text)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(text)


if __name__ == "__main__":
    main()
