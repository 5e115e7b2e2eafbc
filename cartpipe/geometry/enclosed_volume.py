"""Volume enclosed by a closed, consistently oriented triangle mesh (divergence theorem).

Method: docs/methods/volume-area.md
"""

from __future__ import annotations

import numpy as np

FACES_PER_BLOCK = 1 << 16


def enclosed_volume(vertices: np.ndarray, faces: np.ndarray, centre: np.ndarray | None = None) -> float:
    """Signed volume of a closed triangle mesh, summed over tetrahedra to the mesh centre.

    The apex is the centre of the bounding box. Of an open surface, the same sum is the
    signed volume of the cone from the apex over it: the difference of two such sums for
    two positions of a surface with the same border is the volume swept between them.
    Method: docs/methods/volume-area.md#volume

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        Closed, consistently oriented; outward normals give a positive volume.
    centre : (3,) float ndarray, optional
        The apex; defaults to the centre of the bounding box of ``vertices``.

    Returns
    -------
    float

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> round(enclosed_volume(v, f), 12)
    0.166666666667
    """
    return float(_triple_products(vertices, faces, centre).sum() / 6.0)


def component_volumes(vertices: np.ndarray, faces: np.ndarray, face_labels: np.ndarray) -> np.ndarray:
    """Signed volume of every closed component of a mesh (outward normals: positive).

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    face_labels : (m,) int ndarray
        Component of every face, 0 to k - 1 (``mesh.face_labels``).

    Returns
    -------
    (k,) float ndarray

    Examples
    --------
    A tetrahedron and a copy wound inwards, 5 units away:

    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> both = np.vstack([v, v + 5]), np.vstack([f, f[:, ::-1] + 4])
    >>> np.round(component_volumes(*both, np.repeat([0, 1], 4)), 12).tolist()
    [0.166666666667, -0.166666666667]
    """
    face_labels = np.asarray(face_labels)
    count = int(face_labels.max()) + 1 if len(face_labels) else 0
    # Any apex gives a closed component's volume; the common one keeps the rounding of enclosed_volume.
    return np.bincount(face_labels, weights=_triple_products(vertices, faces, None), minlength=count) / 6.0


def _triple_products(vertices, faces, centre):
    """Each face's triple product of its corners relative to ``centre`` (default: the bounding-box centre)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if centre is None:
        centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    # Coordinate by coordinate (contiguous columns, one gather each): 3x faster than np.cross on rows.
    x, y, z = (vertices - centre).T.copy()
    # Each face's triple product in blocks of faces (the gathered corners of a whole 1M-face
    # surface would hold ~100 MB), then one sum over all of them: the same sum as in one block.
    triple = np.empty(len(faces))
    for start in range(0, len(faces), FACES_PER_BLOCK):
        first, second, third = faces[start:start + FACES_PER_BLOCK].T
        ax, ay, az = x[first], y[first], z[first]
        bx, by, bz = x[second], y[second], z[second]
        cx, cy, cz = x[third], y[third], z[third]
        triple[start:start + FACES_PER_BLOCK] = (ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz)
                                                 + az * (bx * cy - by * cx))
    return triple
