"""What is wrong with a mesh, in counts a user can act on (``cartpipe inspect``, ``repair``).

A scan exported from a scanner or a segmentation tool can hold duplicate vertices (an
unmerged export), zero-area and duplicate faces, edges shared by three or more faces,
flipped patches, several pieces, or be written in metres. :func:`diagnose` counts each
of these and says in one sentence per problem which step fixes it; ``repair`` reports the
same counts before and after its clean-up, so a paper can state what was changed.
"""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.boundary import edge_connected_face_labels
from cartpipe.geometry.components import substantial_pieces
from cartpipe.geometry.enclosed_volume import enclosed_volume
from cartpipe.geometry.topology import boundary_edge_mask, directed_edges, edge_report
from cartpipe.geometry.units import (
    METRE_SUSPICION_EXTENT,
    MIN_EXTENT_MM,
    MIN_SURFACE_FACES,
    measured_extent,
)
from cartpipe.geometry.vertex_geometry import mean_edge_length


def count_boundary_loops(faces: np.ndarray, n_vertices: int) -> int:
    """Number of connected chains of boundary edges (holes plus outer borders).

    Two loops that touch at a vertex count as one chain.

    Parameters
    ----------
    faces : (m, 3) int ndarray
    n_vertices : int

    Returns
    -------
    int
        0 for a closed surface.

    Examples
    --------
    >>> count_boundary_loops(np.array([[0, 1, 2], [0, 2, 3]]), 4)
    1
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    edges = directed_edges(faces)[boundary_edge_mask(faces)]
    if not len(edges):
        return 0
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_vertices, n_vertices))
    n_labels, labels = connected_components(graph, directed=False)
    return int(len(np.unique(labels[edges[:, 0]])))


def diagnose(vertices: np.ndarray, faces: np.ndarray, min_part_fraction: float = 0.05) -> dict:
    """Topology, duplicates, size and units guess of a triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    min_part_fraction : float
        Components holding at least this share of the largest one's area are substantial parts
        (``substantial_components``), the rest debris (as ``drop_debris`` judges them).

    Returns
    -------
    dict
        Counts (``components``, ``substantial_components``, ``boundary_loops``, ``nonmanifold_edges``,
        ``inconsistent_edges``, ``duplicate_vertices``, ``unreferenced_vertices``,
        ``degenerate_faces``, ``duplicate_faces``), geometry (``bbox_min``, ``bbox_max``,
        ``extent``, ``area``, ``mean_edge_length``, ``volume`` when closed),
        ``units_guess`` and ``problems``: one sentence per problem, with what to do.

    Examples
    --------
    >>> diagnose(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))["boundary_loops"]
    1
    """
    n = len(vertices)
    edges = edge_report(faces)
    extent = float(np.ptp(vertices, axis=0).max())
    areas = triangle_areas(vertices, faces)
    repeated_index = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    degenerate = repeated_index | (areas <= 1e-12 * max(extent, 1e-300) ** 2)
    duplicate_faces = len(faces) - len(np.unique(np.sort(faces, axis=1), axis=0))
    duplicate_vertices = n - len(np.unique(vertices, axis=0))
    unreferenced = n - len(np.unique(faces))
    labels = edge_connected_face_labels(faces)  # components as largest_component and drop_debris count them
    components = len(np.unique(labels))
    substantial = len(substantial_pieces(labels, areas, min_part_fraction)[0]) if len(faces) else 0
    measured = measured_extent(vertices, faces) if len(faces) else extent
    report = {
        "vertices": n,
        "faces": len(faces),
        "components": components,
        "substantial_components": substantial,
        "boundary_edges": edges.boundary_edges,
        "boundary_loops": count_boundary_loops(faces, n),
        "nonmanifold_edges": edges.nonmanifold_edges,
        "inconsistent_edges": edges.inconsistent_edges,
        "duplicate_vertices": int(duplicate_vertices),
        "unreferenced_vertices": int(unreferenced),
        "degenerate_faces": int(degenerate.sum()),
        "duplicate_faces": int(duplicate_faces),
        "bbox_min": vertices.min(axis=0).tolist(),
        "bbox_max": vertices.max(axis=0).tolist(),
        "extent": extent,
        "area": float(areas.sum()),
        "mean_edge_length": mean_edge_length(vertices, faces),
        "closed": edges.is_closed_oriented_manifold,
        # judged like `load` does: on the largest pieces, not on stray vertices or specks
        "measured_extent": measured,
        "units_guess": "m" if measured < METRE_SUSPICION_EXTENT else "cm" if measured < MIN_EXTENT_MM else "mm",
    }
    if report["closed"]:
        report["volume"] = enclosed_volume(vertices, faces)
    report["problems"] = _problems(report)
    return report


def _problems(r) -> list:
    problems = []
    if r["faces"] < MIN_SURFACE_FACES:
        problems.append(f"only {r['faces']} triangle(s): `load` refuses fewer than {MIN_SURFACE_FACES}; "
                        "check that the file is the full export")
    if r["units_guess"] == "m":
        problems.append(f"the surface spans {r['measured_extent']:.3g} units: it is probably in metres; load it "
                        "with `units: m`")
    if r["units_guess"] == "cm":
        problems.append(f"the surface spans {r['measured_extent']:.3g} units: it is probably in centimetres (or a "
                        "specimen smaller than a human joint); load it with `units: cm` (or lower min_extent_mm)")
    if r["components"] > 1:
        parts, debris = r["substantial_components"], r["components"] - r["substantial_components"]
        if r["duplicate_vertices"] and r["components"] >= r["faces"] // 2:
            # An export that writes each face with corners of its own: the pieces are no parts.
            problems.append(f"{r['components']} separate components from {r['faces']} faces: the faces do not share "
                            f"their corners ({r['duplicate_vertices']} duplicate vertices, an unmerged export): "
                            "add a `repair` step after `load`, which merges them")
        elif parts > 1:
            problems.append(f"{r['components']} separate components, {parts} of them substantial (e.g. two tibial "
                            f"plateaus or compartments) and {debris} debris: the shipped pipelines keep every "
                            "substantial part (`drop_debris`); `largest_component` would measure the largest only")
        else:
            problems.append(f"{r['components']} separate components: one surface and {debris} pieces of debris, "
                            "which `drop_debris` removes")
    for key, what in (("duplicate_vertices", "duplicate vertices"), ("degenerate_faces", "zero-area faces"),
                      ("duplicate_faces", "duplicate faces"), ("nonmanifold_edges", "non-manifold edges"),
                      ("inconsistent_edges", "edges with inconsistent winding (flipped patches)")):
        if r[key]:
            problems.append(f"{r[key]} {what}: add a `repair` step after `load`")
    if r["unreferenced_vertices"]:
        problems.append(f"{r['unreferenced_vertices']} vertices used by no face (harmless; `repair` drops them)")
    return problems
