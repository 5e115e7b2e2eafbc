"""The per-vertex fields of the ``distance`` kernel: closest points of one surface's vertices on another.

Method: docs/methods/distance.md.
"""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.areas import triangle_normals
from cartpipe.geometry.closest_point import TriangleMeshIndex, closest_on_boundary
from cartpipe.geometry.layer_side import minority_side_share
from cartpipe.geometry.vertex_geometry import vertex_areas

FIELDS = ("distance", "closest_point", "closest_face", "closest_on_boundary")
METHODS = ("exact", "paper")
# Two surfaces are the same surface when this share of each one's vertices lies on the
# other (within COINCIDENT_RELATIVE of the mesh size): touching cartilages in contact share
# a quarter of their vertices at most (the libhip hips without gap: 27 % within 0.1 mm).
IDENTICAL_SHARE = 0.9
COINCIDENT_RELATIVE = 1e-9
# A clean layer has no vertex behind the other surface. Measured, share of the cartilage's
# area behind the bone: synthetic layers with 0.03 mm noise, flaps and overhang 0-0.1 %;
# the Lenhart knee (a model with local crossings up to 1 mm deep) 1.3 % (patella), 1.8 %
# (femur), 4.1 % (tibia on its bone patches), 5.5 % (tibia on the whole tibia); cartilage
# pushed 1.5 mm into the bone 36-49 %.
MAX_BEHIND_FRACTION = 0.1


def closest_fields(points, vertices, faces, method="exact", face_pair=None, point_pair=None, edges=None,
                   boundary_vertices=None) -> dict:
    """The fields of :data:`FIELDS` for ``points`` measured against the mesh ``(vertices, faces)``.

    Parameters
    ----------
    points : (n, 3) float ndarray
    vertices : (p, 3) float ndarray
    faces : (m, 3) int ndarray
    method : {"exact", "paper"}
        See :meth:`cartpipe.geometry.closest_point.TriangleMeshIndex.closest_points`.
    face_pair, point_pair : (m,) and (n,) int ndarray, optional
        Pair labels (``pair_parts``): each point is then measured against the faces of its
        own pair only. Every pair is a union of whole parts, so its border is the whole
        mesh's border there. Faces and vertices stay indexed in the whole mesh.
    edges : EdgeReport, optional
        :func:`cartpipe.geometry.topology.edge_report` of ``faces`` (``Mesh.edge_report``),
        when the caller has it; used when there are no pairs.
    boundary_vertices : (p,) bool ndarray, optional
        :func:`cartpipe.geometry.topology.boundary_vertex_mask` of ``faces``
        (``Mesh.boundary_vertex_mask``), when the caller has it; used when there are no pairs.

    Returns
    -------
    dict of str to ndarray
        ``distance`` (n,), ``closest_point`` (n, 3), ``closest_face`` (n,),
        ``closest_on_boundary`` (n,) bool.

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> found = closest_fields(np.array([[0.2, 0.2, 1.0]]), v, np.array([[0, 1, 2]]))
    >>> found["distance"].tolist(), found["closest_on_boundary"].tolist()
    ([1.0], [False])
    """
    points = np.asarray(points, dtype=np.float64)
    if point_pair is None:
        return _closest_fields(points, vertices, faces, method, edges, boundary_vertices)
    fields = {name: None for name in FIELDS}
    for pair in np.unique(point_pair):
        which = point_pair == pair
        face_index = np.flatnonzero(face_pair == pair)
        part_faces = faces[face_index]
        used = np.zeros(len(vertices), dtype=bool)
        used[part_faces.ravel()] = True
        vertex_index = np.flatnonzero(used)
        found = _closest_fields(points[which], vertices[vertex_index], (np.cumsum(used) - 1)[part_faces], method)
        found["closest_face"] = face_index[found["closest_face"]]
        for name, values in found.items():
            if fields[name] is None:
                fields[name] = np.zeros((len(points),) + values.shape[1:], dtype=values.dtype)
            fields[name][which] = values
    return fields


def _closest_fields(points, vertices, faces, method, edges=None, boundary_vertices=None):
    found = TriangleMeshIndex(vertices, faces).closest_points(points, method)
    return {
        "distance": found.distance,
        "closest_point": found.point,
        "closest_face": found.face,
        "closest_on_boundary": closest_on_boundary(faces, len(vertices), found.face, found.barycentric,
                                                   edges=edges, boundary_vertices=boundary_vertices),
    }


def coincident_share(distances, vertices, other_vertices, size=None) -> float:
    """Share of the points lying on the other surface (within :data:`COINCIDENT_RELATIVE` of the larger size).

    Parameters
    ----------
    distances : (n,) float ndarray
        Distance of each of ``vertices`` to the other surface.
    vertices, other_vertices : (n, 3) and (k, 3) float ndarrays
    size : float, optional
        The larger bounding-box extent of the two (what is computed from them when not
        given), when the caller has it: a kernel measuring both ways computes it once.

    Returns
    -------
    float

    Examples
    --------
    >>> coincident_share(np.array([0.0, 1.0]), np.eye(3), np.eye(3))
    0.5
    """
    if size is None:
        size = max(float(np.ptp(vertices, axis=0).max()), float(np.ptp(other_vertices, axis=0).max()))
    return float(np.mean(distances <= COINCIDENT_RELATIVE * size))


def behind_share(vertices, faces, other_vertices, other_faces, fields, face_areas=None,
                 other_face_normals=None) -> float:
    """Share of a surface's area behind the other surface (:func:`minority_side_share`).

    Judged for the vertices whose closest point is inside the other surface, not on its
    border, from the :func:`closest_fields` of the surface's vertices.

    Parameters
    ----------
    vertices, faces : the surface (float (n, 3) and int (m, 3) ndarrays)
    other_vertices, other_faces : the other surface
    fields : dict
        :func:`closest_fields` of ``vertices`` on the other surface.
    face_areas : (m,) float ndarray, optional
        Areas of ``faces`` (``Mesh.face_areas``), when the caller has them.
    other_face_normals : (k, 3) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_normals` of ``other_faces``
        (``Mesh.face_normal_vectors``), when the caller has them.

    Returns
    -------
    float

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> f = np.array([[0, 1, 2]])
    >>> lifted = v * 0.5 + [0.1, 0.1, 1.0]
    >>> behind_share(lifted, f, v, f, closest_fields(lifted, v, f))
    0.0
    """
    inside = ~fields["closest_on_boundary"] & (fields["distance"] > 0)
    if other_face_normals is None:
        normals = triangle_normals(other_vertices, other_faces[fields["closest_face"]])
    else:
        normals = other_face_normals[fields["closest_face"]]
    return minority_side_share(vertices, vertex_areas(vertices, faces, face_areas), fields["closest_point"],
                               normals, inside)
