"""Thickness rays, nearest-point thickness and map rendering on a 300k-face synthetic layer.

Run by hand from the repository root::

    python benchmarks/bench_thickness.py [--faces 300000] [--repeat 3]

Prints a table (best of ``--repeat`` runs, seconds) and writes it to
``benchmarks/results/thickness.txt``. The machine is shared: the load average is
printed with the figures; rerun when it is low.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
from pathlib import Path

import numpy as np
import trimesh

from _common import best_of  # benchmarks/ is on sys.path when run as a script
from cartpipe.context import KernelContext
from cartpipe.meshio import read_mesh
from cartpipe.apps.synth import SpecimenParams, generate_specimen, load_truth
from cartpipe.values import Mesh
from cartpipe.geometry.raycast import RayCaster
from cartpipe.geometry.raster.colormaps import lookup_table
from cartpipe.geometry.raster.field_map import render_view
from cartpipe.geometry.raster.map_figure import map_figure
from cartpipe.geometry.normals import averaging_operator
from cartpipe.geometry.positions import surface_at_scale
from cartpipe.geometry.vertex_geometry import vertex_areas, vertex_normals
from cartpipe.geometry.thickness import nearest_thickness
from cartpipe.kernels.thickness import thickness
from cartpipe.stats.field_statistics import field_statistics

RESULTS = Path(__file__).resolve().parent / "results" / "thickness.txt"
PURE_PYTHON_SAMPLE = 2000


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, default=300_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    lines = []

    def say(text=""):
        print(text, flush=True)
        lines.append(text)

    with tempfile.TemporaryDirectory() as folder:
        generate_specimen(SpecimenParams.create("layer", faces=args.faces, seed=0), folder)
        truth = load_truth(folder)
        cartilage = Mesh.from_arrays(*read_mesh(Path(folder) / "cartilage.ply"), label="cartilage")
        bone = Mesh.from_arrays(*read_mesh(Path(folder) / "bone.ply"), label="bone")
        true_thickness = truth.thickness_at(bone.vertices)
    say(f"bench_thickness: synthetic layer, cartilage {cartilage.n_faces} faces, bone {bone.n_faces} faces "
        f"({bone.n_vertices} vertices)")
    say(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    say()
    rows = []

    build, caster = best_of(args.repeat, lambda: RayCaster(cartilage.vertices, cartilage.faces))
    rows.append(("RayCaster (Embree scene; its BVH is built at the first query)", build, cartilage.n_faces, "faces"))
    operator_time, operator = best_of(args.repeat, lambda: averaging_operator(bone.vertices, bone.faces,
                                                                              bone.edge_table[1]))
    rows.append(("averaging operator of the normals at scale (bone)", operator_time, bone.n_vertices, "vertices"))
    at_scale, _ = best_of(args.repeat, lambda: surface_at_scale(bone.vertices, bone.faces, 1.0, operator=operator))
    rows.append(("normals and positions at 1 mm (bone, float32 passes)", at_scale, bone.n_vertices, "vertices"))
    normals = vertex_normals(bone.vertices, bone.faces)
    rays, (distance, _) = best_of(args.repeat, lambda: caster.first_hit(bone.vertices, normals, 10.0))
    rows.append(("rays from bone vertices", rays, bone.n_vertices, "rays"))
    a, b, c = (bone.vertices[bone.faces[:, i]] for i in range(3))
    centroids = (a + b + c) / 3.0
    face_normals = np.cross(b - a, c - a)
    face_normals /= np.linalg.norm(face_normals, axis=1)[:, None]
    rays_300k, _ = best_of(args.repeat, lambda: caster.first_hit(centroids, face_normals, 10.0))
    rows.append(("rays from bone face centroids", rays_300k, len(centroids), "rays"))
    ctx = KernelContext(step="bench", pipeline_dir=Path("."), quiet=True)
    params = {"from": "bone", "method": "ray", "max_mm": 10.0, "normals": "as_is"}
    # Fresh meshes for every repeat: a Mesh keeps what it derived (edge table, averaging operator), so
    # reusing one would time the later repeats without that work, unlike a pipeline run.
    def fresh(mesh):
        return Mesh.from_arrays(mesh.vertices, mesh.faces, label=mesh.label)

    kernel_time, pushed = best_of(args.repeat, lambda: thickness(ctx, fresh(cartilage), fresh(bone), **params))
    rows.append(("thickness kernel, ray (all steps)", kernel_time, bone.n_vertices, "vertices"))

    reference = trimesh.Trimesh(cartilage.vertices, cartilage.faces, process=False)
    trimesh_embree, _ = best_of(1, lambda: reference.ray.intersects_location(
        bone.vertices, normals, multiple_hits=False))
    rows.append(("trimesh.ray (embree) intersects_location", trimesh_embree, bone.n_vertices, "rays"))
    sample = np.random.default_rng(0).choice(bone.n_vertices, PURE_PYTHON_SAMPLE, replace=False)
    pure = trimesh.ray.ray_triangle.RayMeshIntersector(reference)
    pure_time, _ = best_of(1, lambda: pure.intersects_first(bone.vertices[sample], normals[sample]))
    rows.append((f"trimesh pure-Python intersector, {PURE_PYTHON_SAMPLE} rays -> extrapolated",
                 pure_time * bone.n_vertices / PURE_PYTHON_SAMPLE, bone.n_vertices, "rays"))

    nearest_time, _ = best_of(1, lambda: nearest_thickness(bone.vertices, cartilage.vertices, cartilage.faces))
    rows.append(("nearest-point thickness (exact closest point)", nearest_time, bone.n_vertices, "points"))

    values = pushed[1].vertex_fields["thickness"]
    table, high = lookup_table("viridis"), float(np.nanmax(values))
    render, (image, scale) = best_of(args.repeat, lambda: render_view(bone.vertices, bone.faces, values, normals,
                                                                      "top", 800, table, 0.0, high))
    rows.append(("render_map: one 800 px view (z-buffer)", render, bone.n_faces, "faces"))

    def write_png(folder):
        figure = map_figure([image], [scale], [""], table=table, low=0.0, high=high, extend="neither",
                            field_label="thickness (mm)", title="bench", subtitle="thickness", no_value="",
                            dpi=300)
        with open(Path(folder) / "map.png", "wb") as stream:
            figure.save("map.png", stream, 300)

    with tempfile.TemporaryDirectory() as folder:
        png, _ = best_of(args.repeat, lambda: write_png(folder))
    rows.append(("render_map: PNG with colour bar, 300 dpi (no matplotlib)", png, 1, "image"))

    width = max(len(r[0]) for r in rows)
    say(f"{'step':<{width}}  {'seconds':>8}  {'items':>8}  per second")
    for name, seconds, count, unit in rows:
        say(f"{name:<{width}}  {seconds:8.3f}  {count:8d}  {count / seconds:12,.0f} {unit}/s")
    interior = np.isfinite(true_thickness) & np.isfinite(distance)
    error = np.abs(distance[interior] - true_thickness[interior])
    say()
    say(f"accuracy of the rays vs the analytic thickness ({interior.sum()} vertices with both): "
        f"median {np.median(error):.2e} mm, p99 {np.percentile(error, 99):.2e} mm, max {error.max():.2e} mm")
    say(f"misses: {pushed[2]:.3f} % of {pushed[3]:.0f} rays")
    stats = field_statistics(values, vertex_areas(bone.vertices, bone.faces))
    for ours, theirs in (("area_weighted_mean", "mean_normal_thickness_area_weighted"), ("cov", "thickness_cov"),
                         ("min", "thickness_min"), ("max", "thickness_max")):
        say(f"thickness_{ours}: {stats[ours]:.5f}, truth {truth[theirs]:.5f} "
            f"({100 * (stats[ours] / truth[theirs] - 1):+.3f} %)")
    say(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
