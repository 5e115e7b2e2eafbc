"""Benchmark of the ``distance`` kernel (issue 4): ``exact`` and ``paper`` against Open3D and libigl.

Run by hand (not collected by pytest)::

    pip install ".[bench]"      # Open3D, for comparison only
    python benchmarks/bench_distance.py [--faces 300000] [--repeats 3]

Generates synthetic specimens with ``cartpipe.apps.synth``, then times, in this one process and
interleaved round by round (the machine is shared, so loads drift), the distance from
every vertex of each surface to the other surface, both directions:

* ``exact`` / ``paper``: :class:`cartpipe.geometry.closest_point.TriangleMeshIndex` (index build
  included). ``exact`` is fcpw's BVH where fcpw is installed (float32 face search, queries
  in Morton order), and libigl's AABB tree alone (float64; what Linux aarch64 runs, timed
  as its own row with ``CARTPIPE_ACCELERATORS=off``), with the point, barycentric weights
  and distance computed on the face in float64 (what Open3D's call gives is the distance
  alone); the ``distance`` kernel also finds the nearest vertex (libigl's AABB tree over
  the vertices), timed as its own row;
* Open3D ``RaycastingScene.compute_distance`` (scene build included; float32);
* libigl ``point_mesh_squared_distance`` called directly (AABB tree build included;
  float64; points in file order), what cartpipe used before fcpw.

It also reports how often and by how much ``paper`` overestimates the ``exact`` distance
on several specimens, the agreement with the peers, and the peak memory of a process that
runs the ``distance`` kernel alone. The table is printed and written to
``benchmarks/results/distance.txt``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from _common import Report  # noqa: E402  (benchmarks/ is on sys.path when run as a script)
from cartpipe.apps.synth import SpecimenParams, generate_specimen  # noqa: E402
from cartpipe.geometry.accelerators import SWITCH  # noqa: E402
from cartpipe.geometry.closest_point import TriangleMeshIndex  # noqa: E402

PAPER_ERROR_MM = 1e-9
SPECIMENS = {
    # name: (kind, scan options, file names)
    "layer (clean)": ("layer", {}, ("cartilage", "bone")),
    "layer (scanned)": ("layer", {"noise_mm": 0.02, "holes": 2, "overhang_mm": 1.0, "tissue_mm": 0.5},
                        ("cartilage", "bone")),
    "contact": ("contact", {}, ("surface_a", "surface_b")),
    "sphere-shell": ("sphere-shell", {}, ("cartilage", "bone")),
}
TIMED = "layer (scanned)"


def load_pair(folder, names):
    meshes = []
    for name in names:
        tm = trimesh.load(folder / f"{name}.ply", process=False)
        meshes.append((np.asarray(tm.vertices, dtype=np.float64), np.asarray(tm.faces, dtype=np.int64)))
    return meshes


def ours(pair, method, with_nearest_vertex=False, accelerators=True):
    """Both directions, by default as the kernel computes them (no nearest vertex): the distances per direction."""
    if not accelerators:
        os.environ[SWITCH] = "off"
        try:
            return ours(pair, method, with_nearest_vertex)
        finally:
            del os.environ[SWITCH]
    (va, fa), (vb, fb) = pair
    directions = ((va, (vb, fb)), (vb, (va, fa)))
    if method == "exact":
        return [TriangleMeshIndex(vertices, faces).exact(points, with_nearest_vertex=with_nearest_vertex).distance
                for points, (vertices, faces) in directions]
    return [TriangleMeshIndex(vertices, faces).paper(points).distance for points, (vertices, faces) in directions]


def open3d_both(pair):
    import open3d as o3d

    (va, fa), (vb, fb) = pair
    result = []
    for points, (vertices, faces) in ((va, (vb, fb)), (vb, (va, fa))):
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(faces.astype(np.uint32)))
        result.append(scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy().astype(np.float64))
    return result


def igl_both(pair):
    import igl

    (va, fa), (vb, fb) = pair
    return [np.sqrt(igl.point_mesh_squared_distance(points, vertices, faces)[0])
            for points, (vertices, faces) in ((va, (vb, fb)), (vb, (va, fa)))]


def available(module):
    try:
        __import__(module)
        return True
    except ImportError as exc:
        print(f"note: {module} unavailable ({exc}); skipped", file=sys.stderr)
        return False


def timed(function):
    load = os.getloadavg()[0]
    started = time.perf_counter()
    result = function()
    return result, time.perf_counter() - started, load


def peak_memory_mb(folder, names):
    """Peak RSS of a fresh process that loads the pair and runs the ``distance`` kernel (exact, both).

    Read from VmHWM (Linux): ``ru_maxrss`` would carry over the parent's peak across exec.
    """
    code = f"""
import re, sys
from pathlib import Path
sys.path.insert(0, {str(REPO)!r})
import trimesh
from cartpipe.context import KernelContext
from cartpipe.values import Mesh
from cartpipe.kernels.distance import distance
meshes = []
for name in {list(names)!r}:
    tm = trimesh.load(Path({str(folder)!r}) / (name + ".ply"), process=False)
    meshes.append(Mesh.from_arrays(tm.vertices, tm.faces, label=name))
def peak():
    return int(re.search(r"VmHWM:\\s+(\\d+)", Path("/proc/self/status").read_text()).group(1)) / 1024
before = peak()
distance(KernelContext(step="bench", pipeline_dir=Path("."), quiet=True), *meshes, method="exact", both=True)
print(before, peak())
"""
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if completed.returncode != 0:
        raise RuntimeError(f"memory probe failed:\n{completed.stderr}")
    before, peak = completed.stdout.split()
    return float(before), float(peak)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, default=300_000, help="triangles per surface (default 300000)")
    parser.add_argument("--repeats", type=int, default=3, help="timing rounds (default 3)")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "distance.txt")
    args = parser.parse_args(argv)

    say = Report()

    say(f"# distance benchmark: {args.faces} faces per surface, {args.repeats} interleaved rounds")
    say(f"# {platform.platform()}, Python {platform.python_version()}, numpy {np.__version__}, "
        f"{os.cpu_count()} CPUs; load average at start {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        pairs, folders = {}, {}
        for number, (name, (kind, scan, names)) in enumerate(SPECIMENS.items()):
            params = SpecimenParams.create(kind, faces=args.faces, seed=1, **scan)
            folders[name] = generate_specimen(params, Path(tmp) / f"specimen{number}")
            pairs[name] = load_pair(folders[name], names)
        (va, fa), (vb, fb) = pairs[TIMED]
        say(f"# timed specimen: {TIMED}, {len(fa)} + {len(fb)} faces, {len(va)} + {len(vb)} vertices")

        runners = {"exact (ours, the kernel)": lambda: ours(pairs[TIMED], "exact"),
                   "exact, libigl alone (every platform)": lambda: ours(pairs[TIMED], "exact", False, False),
                   "exact + nearest vertex (before s6)": lambda: ours(pairs[TIMED], "exact", with_nearest_vertex=True),
                   "paper (ours)": lambda: ours(pairs[TIMED], "paper")}
        if available("open3d"):
            runners["Open3D compute_distance"] = lambda: open3d_both(pairs[TIMED])
        if available("igl"):
            runners["libigl point_mesh_squared_distance"] = lambda: igl_both(pairs[TIMED])
        times = {name: [] for name in runners}
        loads = {name: [] for name in runners}
        results = {}
        for _ in range(args.repeats):
            for name, run in runners.items():
                results[name], seconds, load = timed(run)
                times[name].append(seconds)
                loads[name].append(load)

        say()
        say("## Time for both directions (s; index/scene/tree build included)")
        say(f"{'method':38s} {'min':>7s} {'median':>7s}  {'load (1-min avg) per round':s}")
        for name in runners:
            say(f"{name:38s} {min(times[name]):7.2f} {statistics.median(times[name]):7.2f}  "
                + " ".join(f"{x:.1f}" for x in loads[name]))
        if "Open3D compute_distance" in times:
            for name in ("exact (ours, the kernel)", "exact, libigl alone (every platform)"):
                ratio = min(times[name]) / min(times["Open3D compute_distance"])
                verdict = "met" if ratio <= 0.5 else "NOT met"
                say(f"target 'exact both ways at most 0.5x Open3D' ({name}): {verdict} "
                    f"({ratio:.2f}x, best times)")
        exact = results["exact (ours, the kernel)"]
        say()
        say("## Agreement of exact with the peers (max |difference|, mm, per direction)")
        for name in runners:
            if name != "exact (ours, the kernel)":
                say(f"{name:38s} " + "  ".join(f"{np.abs(e - r).max():.2e}" for e, r in zip(exact, results[name])))

        say()
        say("## paper vs exact: vertices where paper overestimates by > 1e-9 mm")
        say(f"{'specimen, direction':44s} {'vertices':>9s} {'wrong':>7s} {'%':>6s} {'max mm':>9s} {'mean mm':>9s}")
        for name, (kind, _, names) in SPECIMENS.items():
            exact_distances, paper_distances = ours(pairs[name], "exact"), ours(pairs[name], "paper")
            for (source, target), e, p in zip(((names[0], names[1]), (names[1], names[0])),
                                              exact_distances, paper_distances):
                excess = p - e
                wrong = excess > PAPER_ERROR_MM
                mean = excess[wrong].mean() if wrong.any() else 0.0
                say(f"{name + ', ' + source + ' -> ' + target:44s} {len(e):9d} {wrong.sum():7d} "
                    f"{100 * wrong.mean():6.2f} {excess.max():9.2e} {mean:9.2e}")
                # exact's float32 face search can lose a near tie that paper's float64 1-ring wins.
                lost = -excess > PAPER_ERROR_MM
                say(f"{'':44s}   exact above paper (float32 ties) at {lost.sum()} vertices, "
                    f"by at most {max(-excess.min(), 0.0):.1e} mm")

        before, peak = peak_memory_mb(folders[TIMED], SPECIMENS[TIMED][2])
        say()
        say(f"## Peak RSS of a process running the distance kernel (exact, both) on the timed pair: "
            f"{peak:.0f} MB (after loading the meshes: {before:.0f} MB)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    say.save(args.out)
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
