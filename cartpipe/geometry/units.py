"""Units of a loaded mesh: scale factors to mm, and the measured extent that tells metres from mm.

Method: docs/methods/units.md
"""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.boundary import edge_connected_face_labels

# Inches too: some scanner and CAD software exports in them (a 55 mm cartilage is 2.2 in).
SCALE_TO_MM = {"mm": 1.0, "cm": 10.0, "in": 25.4, "m": 1000.0}

# A joint surface in mm spans tens of mm; the same surface in metres spans hundredths.
METRE_SUSPICION_EXTENT = 1.0

# Human joint surfaces span 20-100 mm: 10 mm catches every such surface exported in cm
# (2-10 units); a smaller specimen (a small animal) lowers min_extent_mm.
MIN_EXTENT_MM = 10.0

# No joint surface spans 2 m: a file that would is in a smaller unit than declared.
MAX_EXTENT_MM = 2000.0

# A joint's cartilage spans 20-150 mm (a knee's femoral cartilage the most): one over 300 mm
# is in a smaller unit than declared (a mm file read as cm: 10x; a file converted from
# inches to mm twice: 25.4x), which a bone (a whole femur spans ~500 mm) would pass under
# MAX_EXTENT_MM. The shipped pipelines set it as max_extent_mm on their cartilage loads.
MAX_CARTILAGE_EXTENT_MM = 300.0

# A tetrahedron is the smallest closed surface; fewer faces cannot be a scan of a joint.
MIN_SURFACE_FACES = 4


def measured_extent(vertices: np.ndarray, faces: np.ndarray, face_labels: np.ndarray | None = None,
                    face_areas: np.ndarray | None = None) -> float:
    """Largest bounding-box side of the largest pieces of a mesh that hold half its area.

    Method: docs/methods/units.md#which-units-a-file-is-in

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        At least one face; unreferenced vertices do not count.
    face_labels : (m,) int ndarray, optional
        ``edge_connected_face_labels(faces)``, when already at hand.
    face_areas : (m,) float ndarray, optional
        ``triangle_areas(vertices, faces)``, when already at hand.

    Returns
    -------
    float
        In the file's units.

    Examples
    --------
    A unit triangle and a speck 1000 units away: the speck does not count.

    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [1000, 0, 0], [1000.1, 0, 0], [1000, 0.1, 0]])
    >>> measured_extent(v, np.array([[0, 1, 2], [3, 4, 5]]))
    1.0
    """
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    labels = edge_connected_face_labels(faces) if face_labels is None else face_labels
    area = np.bincount(labels, weights=triangle_areas(vertices, faces) if face_areas is None else face_areas)
    by_area = np.argsort(-area, kind="stable")
    needed = int(np.searchsorted(np.cumsum(area[by_area]), 0.5 * area.sum())) + 1
    counted = np.zeros(len(area), dtype=bool)
    counted[by_area[:needed]] = True
    return span(vertices, faces[counted[labels]])


def span(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Largest bounding-box side of the vertices the faces use.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        At least one face.

    Returns
    -------
    float
        In the unit of ``vertices``; vertices no face uses do not count.

    Examples
    --------
    >>> span(np.array([[0., 0, 0], [2, 0, 0], [0, 1, 0], [50, 50, 50]]), np.array([[0, 1, 2]]))
    2.0
    """
    # A mask, not np.unique: 2M faces in 0.1 s.
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.ravel()] = True
    return float(np.ptp(vertices[used], axis=0).max())
