"""Filling the holes of a scanned surface with quality patches (Grabner et al. 2007, Section 3.2).

Which loops are holes, and the patches put in them (:mod:`.patches`), one hole at a time.
Method: docs/methods/hole-filling.md

References: see :mod:`cartpipe.geometry.hole_filling`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cartpipe.geometry.areas import triangle_areas, vector_area
from cartpipe.geometry.boundary import boundary_loops, edge_connected_face_labels, loop_lengths
from cartpipe.geometry.hole_filling.height_field import fit_height_field
from cartpipe.geometry.hole_filling.patches import fairing_patch, plane_fit_patch
from cartpipe.geometry.hole_filling.polygons import triangle_min_angles
from cartpipe.geometry.topology import directed_edges, edge_report


@dataclass
class HoleFillResult:
    """What :func:`fill_holes` returns.

    Attributes
    ----------
    vertices : (n + p, 3) ndarray
        Input vertices followed by the new patch vertices.
    faces : (m + q, 3) ndarray
        Input faces followed by the patch faces.
    face_hole : (m + q,) int ndarray
        Index into ``holes`` of the patch each face belongs to, -1 for input faces.
    holes : list of dict
        One row per filled hole (see :func:`fill_holes`).
    open_loops : list of dict
        Boundary loops left open and why.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_hole: np.ndarray
    holes: list = field(default_factory=list)
    open_loops: list = field(default_factory=list)


def fill_holes(vertices, faces, *, keep_border=True, max_perimeter_mm=0.0, max_edges=0,
               fit_rings=4, fit_degree=4, min_angle_deg=30.0, max_area_factor=2.0,
               report=None, loops=None, face_labels=None) -> HoleFillResult:
    """Fill the holes of an oriented manifold surface with quality patches on a fitted surface.

    Method: docs/methods/hole-filling.md

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        Consistently oriented and edge-manifold. A loop that passes a pinch vertex
        twice stays open (a patch would make the vertex non-manifold).
    keep_border : bool
        Leave the longest boundary loop (by perimeter) of each connected component
        open: it is the outer border of the scanned surface, not a hole.
    max_perimeter_mm, max_edges : float, int
        Loops longer than this (perimeter in mm, or number of edges) stay open;
        0 means no limit.
    fit_rings : int
        Rings of vertices around the hole used to fit the local surface (>= 1).
    fit_degree : int
        Highest degree of the polynomial height field (the degree used is chosen
        per hole by the Bayesian information criterion, see :func:`fit_height_field`).
    min_angle_deg : float
        Smallest angle of the patch triangles (Grabner: 30).
    max_area_factor : float
        Largest patch triangle area, in units of A, the mean area of the triangles
        on the hole's border edges (Grabner: 2).
    report : EdgeReport, optional
        :func:`cartpipe.geometry.topology.edge_report` of ``faces``, when already at hand.
    loops : list of (k,) int ndarray, optional
        :func:`cartpipe.geometry.boundary.boundary_loops` of ``faces``, when already at hand.
    face_labels : (m,) int ndarray, optional
        :func:`cartpipe.geometry.boundary.edge_connected_face_labels` of ``faces``, when at hand.

    Returns
    -------
    HoleFillResult
        Each ``holes`` row: ``hole`` (index), ``boundary_edges``, ``perimeter_mm``,
        ``border_triangle_area_mm2`` (A), ``added_area_mm2``, ``added_triangles``,
        ``added_vertices``, ``method`` (``plane-fit``, or the fallbacks
        ``fairing-developed`` and ``fairing-circle``),
        ``fallback_reason``, ``fit_residual_mm`` (RMS height residual of the ring
        around the hole), ``fit_degree``, ``min_angle_deg`` and ``max_area_ratio``
        (largest patch triangle / A).

    Raises
    ------
    ValueError
        If the mesh is not an oriented edge-manifold.

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]])
    >>> f = np.array([[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]])
    >>> fill_holes(v, f).holes   # a strip has only its outer border
    []
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    n_vertices = len(vertices)
    seam_face_of = _seam_face_lookup(faces, n_vertices, edge_report(faces) if report is None else report)
    loops = boundary_loops(faces) if loops is None else loops
    perimeters = [float(length) for length in loop_lengths(vertices, loops)]
    open_reasons = _open_loop_reasons(faces, n_vertices, loops, perimeters, seam_face_of, keep_border,
                                      max_perimeter_mm, max_edges, face_labels)
    vertex_faces = _VertexFaces(faces, n_vertices) if not all(open_reasons) else None

    new_vertices, new_faces, face_hole, holes, open_loops = [], [], [], [], []
    n_next = n_vertices
    for loop, perimeter, reason in zip(loops, perimeters, open_reasons):
        if reason:
            open_loops.append({"boundary_edges": len(loop), "perimeter_mm": perimeter, "reason": reason})
            continue
        seam_faces = seam_face_of(loop)
        border_area = float(triangle_areas(vertices, faces[seam_faces]).mean())
        ring, ring_faces = vertex_faces.rings(loop, fit_rings)
        surface = fit_height_field(vertices[ring], vector_area(vertices, ring_faces), fit_degree)
        patch = plane_fit_patch(vertices, faces, loop, seam_faces, surface,
                                 border_area * max_area_factor, min_angle_deg)
        if isinstance(patch, str):
            patch = fairing_patch(vertices, loop, ring_faces, border_area * max_area_factor, min_angle_deg,
                                   reason=patch)
        k = len(loop)
        local_points = np.vstack([vertices[loop], patch.new_vertices])
        areas = triangle_areas(local_points, patch.triangles)
        holes.append({
            "hole": len(holes),
            "boundary_edges": k,
            "perimeter_mm": perimeter,
            "border_triangle_area_mm2": border_area,
            "added_area_mm2": float(areas.sum()),
            "added_triangles": len(patch.triangles),
            "added_vertices": len(patch.new_vertices),
            "method": patch.method,
            "fallback_reason": patch.reason,
            "fit_residual_mm": surface.residual,
            "fit_degree": surface.degree,
            "min_angle_deg": float(triangle_min_angles(local_points, patch.triangles).min()),
            "max_area_ratio": float(areas.max() / border_area),
        })
        global_index = np.concatenate([loop, n_next + np.arange(len(patch.new_vertices))])
        new_vertices.append(patch.new_vertices)
        new_faces.append(global_index[patch.triangles])
        face_hole.append(np.full(len(patch.triangles), len(holes) - 1))
        n_next += len(patch.new_vertices)

    return HoleFillResult(
        vertices=np.vstack([vertices, *new_vertices]),
        faces=np.vstack([faces, *new_faces]),
        face_hole=np.concatenate([np.full(len(faces), -1), *face_hole]).astype(np.int64),
        holes=holes,
        open_loops=open_loops,
    )


def _open_loop_reasons(faces, n_vertices, loops, perimeters, seam_face_of, keep_border, max_perimeter_mm,
                       max_edges, face_labels=None):
    """Why each loop stays open ('' when it is a hole to fill); ``seam_face_of`` from :func:`_seam_face_lookup`."""
    reasons = [""] * len(loops)
    if keep_border and loops:
        # Edge-connected pieces, found through the face that walks each loop's first edge:
        # a piece hanging on by a single vertex has its own outer border, which is not a
        # hole of the piece it touches (and a pinch vertex belongs to both).
        face_label = edge_connected_face_labels(faces) if face_labels is None else face_labels
        owner = [seam_face_of(loop)[0] for loop in loops]
        longest = {}
        for i, (loop, perimeter) in enumerate(zip(loops, perimeters)):
            label = int(face_label[owner[i]])
            if label not in longest or perimeter > perimeters[longest[label]]:
                longest[label] = i
        for i in longest.values():
            reasons[i] = "outer border (longest loop of its component)"
    loop_count = np.bincount(np.concatenate([np.unique(loop) for loop in loops]), minlength=n_vertices) \
        if loops else np.zeros(n_vertices, dtype=np.int64)
    for i, (loop, perimeter) in enumerate(zip(loops, perimeters)):
        if reasons[i]:
            continue
        if len(np.unique(loop)) < len(loop):
            reasons[i] = "the loop passes a pinch vertex twice (a patch would make it non-manifold)"
        elif (loop_count[loop] > 1).any():
            reasons[i] = ("the loop touches another border at a pinch vertex (a patch could overlap "
                          "the piece hanging there)")
        elif max_perimeter_mm > 0 and perimeter > max_perimeter_mm:
            reasons[i] = f"perimeter {perimeter:.3f} mm > max_perimeter_mm"
        elif max_edges > 0 and len(loop) > max_edges:
            reasons[i] = f"{len(loop)} edges > max_edges"
    return reasons


def _seam_face_lookup(faces, n_vertices, report):
    """A function: ordered loop -> the face on each of its edges (loop[i] -> loop[i+1]).

    ``report``: the :func:`edge_report` of ``faces``. Raises ``ValueError`` unless the mesh is
    an oriented edge-manifold.
    """
    if report.nonmanifold_edges or report.inconsistent_edges:
        raise ValueError(f"{report.nonmanifold_edges} non-manifold edges and {report.inconsistent_edges} "
                         "edges with inconsistent winding")
    on_boundary = np.flatnonzero(report.boundary_edge)
    directed = directed_edges(faces)[on_boundary]
    keys = directed[:, 0] * np.int64(n_vertices) + directed[:, 1]
    order = np.argsort(keys)
    boundary_keys, owner = keys[order], (on_boundary % len(faces))[order]

    def lookup(loop):
        return owner[np.searchsorted(boundary_keys, loop * np.int64(n_vertices) + np.roll(loop, -1))]

    return lookup


class _VertexFaces:
    """The faces around every vertex (CSR arrays), for growing rings around a hole."""

    def __init__(self, faces, n_vertices):
        self.faces = faces
        order = np.argsort(faces.ravel(), kind="stable")
        self.face_of = order // 3
        self.start = np.concatenate([[0], np.cumsum(np.bincount(faces.ravel(), minlength=n_vertices))])

    def around(self, vertices):
        """Indices of the faces touching ``vertices`` (with repeats)."""
        starts, counts = self.start[vertices], self.start[vertices + 1] - self.start[vertices]
        offsets = np.repeat(starts - np.cumsum(counts) + counts, counts) + np.arange(counts.sum())
        return self.face_of[offsets]

    def rings(self, seeds, rings):
        """Vertices within ``rings`` edges of ``seeds`` (sorted), and the faces among them."""
        reached = np.unique(seeds)
        frontier = reached
        for _ in range(rings):
            frontier = np.setdiff1d(self.faces[self.around(frontier)], reached)
            reached = np.union1d(reached, frontier)
        touching = self.faces[np.unique(self.around(reached))]
        return reached, touching[np.all(np.isin(touching, reached), axis=1)]
