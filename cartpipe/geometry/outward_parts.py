"""Parts of a closed mesh wound against the rest (an export with one part inside out), reversed.

Used for a cartilage solid in several parts and for a closed bone, whose outside their
enclosed volume tells (:func:`cartpipe.geometry.enclosed_volume.component_volumes`).
"""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.enclosed_volume import component_volumes


def parts_wound_outwards(vertices, faces, face_labels, volume):
    """The faces with every part wound against the whole closed mesh's orientation reversed, and how many were.

    A part whose signed volume has the other sign than the whole's is a part exported inwards,
    unless its bounding box lies inside another part's: then it is a cavity, wound inwards on purpose
    (a bone's marrow cavity, a hollow in a solid).

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        A closed, consistently wound mesh (each part closed).
    face_labels : (m,) int ndarray
        Edge-connected part of every face (``Mesh.face_labels``), from 0.
    volume : float
        Its sign is the orientation the parts are judged against: the whole mesh's
        :func:`cartpipe.geometry.enclosed_volume.enclosed_volume` (the majority's), or 1.0 for
        outwards (a mesh whose outside is known, a bone).

    Returns
    -------
    faces : (m, 3) int ndarray
        ``faces`` itself when no part is reversed, else a copy.
    reversed : int
        Parts reversed.

    Examples
    --------
    Two unit cubes 3 apart, the second wound inwards, and a small cube inside the first, wound
    inwards (a cavity), judged against outwards:

    >>> import trimesh
    >>> cube = trimesh.creation.box()
    >>> vertices = np.vstack([cube.vertices, cube.vertices + [3, 0, 0], 0.5 * cube.vertices])
    >>> faces = np.vstack([cube.faces, cube.faces[:, ::-1] + 8, cube.faces[:, ::-1] + 16])
    >>> labels = np.repeat([0, 1, 2], 12)
    >>> fixed, count = parts_wound_outwards(vertices, faces, labels, 1.0)
    >>> count, bool((fixed[12:24] == cube.faces + 8).all()), bool((fixed[24:] == faces[24:]).all())
    (1, True, True)
    """
    if len(faces) == 0 or face_labels.max() == 0:
        return faces, 0
    volumes = component_volumes(vertices, faces, face_labels)
    sign = 1.0 if volume >= 0 else -1.0
    against = np.flatnonzero(sign * volumes < 0)
    if not len(against):
        return faces, 0
    corners = vertices[faces[:, 0]]
    low = np.full((len(volumes), 3), np.inf)
    high = np.full((len(volumes), 3), -np.inf)
    np.minimum.at(low, face_labels, corners)
    np.maximum.at(high, face_labels, corners)
    along = np.flatnonzero(sign * volumes >= 0)
    cavity = [bool(np.any(np.all((low[along] <= low[k]) & (high[k] <= high[along]), axis=1))) for k in against]
    reverse = against[~np.array(cavity, dtype=bool)]
    if not len(reverse):
        return faces, 0
    faces = faces.copy()
    flip = np.isin(face_labels, reverse)
    faces[flip] = faces[flip, ::-1]
    return faces, len(reverse)
