"""``cartpipe inspect MESH``: what is wrong with a mesh, before a pipeline trips over it.

Prints components, boundary loops, non-manifold and flipped edges, duplicates,
degenerate faces, the bounding box and a units guess, with what to do about each.
"""

from __future__ import annotations

import json
import sys


def configure_parser(parser):
    parser.add_argument("meshes", nargs="+", metavar="MESH", help="mesh files to inspect")
    parser.add_argument("--json", action="store_true", help="print one JSON object per file")


def run(args) -> int:
    from cartpipe.meshio import read_mesh
    from cartpipe.geometry.diagnose import diagnose
    from cartpipe.kernels._support import MIN_PART_FRACTION

    for path in args.meshes:
        vertices, faces = read_mesh(path)
        report = diagnose(vertices, faces, MIN_PART_FRACTION)
        if args.json:
            json.dump({"file": path, **report}, sys.stdout)
            sys.stdout.write("\n")
        else:
            print(format_report(path, report))
    return 0


def format_report(path, r) -> str:
    low, high = r["bbox_min"], r["bbox_max"]
    lines = [
        f"{path}",
        f"  {r['vertices']} vertices, {r['faces']} faces, {r['components']} component(s)",
        f"  bounding box {_xyz(low)} .. {_xyz(high)} (extent {r['extent']:.4g}"
        + (f"; the surface without stray vertices and specks spans {r['measured_extent']:.4g}"
           if abs(r["measured_extent"] - r["extent"]) > 1e-3 * r["extent"] else "")
        + f"; units look like {r['units_guess']})",
        f"  area {r['area']:.6g}, mean edge length {r['mean_edge_length']:.4g}"
        + (f", closed: volume {r['volume']:.6g}" if r["closed"] else
           f", open: {r['boundary_loops']} boundary loop(s), {r['boundary_edges']} boundary edges"),
        f"  non-manifold edges {r['nonmanifold_edges']}, inconsistent winding {r['inconsistent_edges']}, "
        f"duplicate vertices {r['duplicate_vertices']}, duplicate faces {r['duplicate_faces']}, "
        f"zero-area faces {r['degenerate_faces']}, unreferenced vertices {r['unreferenced_vertices']}",
    ]
    lines += [f"  problem: {p}" for p in r["problems"]] or ["  no problems found"]
    return "\n".join(lines)


def _xyz(values):
    return "(" + ", ".join(f"{v:.4g}" for v in values) + ")"
