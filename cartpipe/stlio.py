"""STL files in numpy: binary by one structured :func:`numpy.frombuffer`, ASCII by one :func:`numpy.fromstring`.

STL stores every facet's three corners and no shared vertices, so a reader also joins the
corners at equal positions. :func:`cartpipe.meshio.read_mesh` read STL through trimesh,
whose import alone takes 0.6 s or more: longer than loading, cleaning and measuring the
Lenhart knee or the libhip hips, which are all STL. This reader gives the same arrays as
that path, value for value and in the same order (checked on every file of
``../shared/real-data`` and on trimesh's own exports):

* **binary**, recognised as trimesh does by the size the header's facet count implies
  (84 + 50 bytes a facet), whatever the first five bytes say; corners are float32,
  widened to float64;
* **ASCII**, a single ``solid ... endsolid``: the text lower-cased, each ``vertex``
  keyword's line parsed as float64 numbers;
* **joining**: corners are rounded to 1e-8 of the file's unit (trimesh's merge tolerance)
  and equal rounded positions share the vertex of their first occurrence, numbered in
  order of first occurrence.

A file it does not read that way (several solids, a count of corner numbers that is not a
multiple of 9, no facet) returns None, and the caller reads it through trimesh as before,
with trimesh's diagnosis of what is wrong.
"""

from __future__ import annotations

import numpy as np

#: A binary STL facet: normal, three corners, attribute bytes (50 bytes, little-endian).
FACET = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])
#: Corners closer than this (in the file's unit) are one vertex: trimesh's ``tol.merge``.
MERGE_DIGITS = 8


def stl_corners(data: bytes):
    """The facets' corners of an STL file, three rows per facet, or None when it is not one this reader takes.

    Inputs
    ------
    data : bytes
        The whole file; an ASCII file already restricted to ASCII bytes
        (:func:`cartpipe.meshio.read_mesh` replaces others by ``?``).

    Outputs
    -------
    (3 m, 3) float64 ndarray or None

    Examples
    --------
    >>> facet = np.zeros(1, FACET); facet["corners"] = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    >>> binary = bytes(80) + (1).to_bytes(4, "little") + facet.tobytes()
    >>> stl_corners(binary).tolist()
    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    >>> text = b"solid t\\nfacet normal 0 0 1\\nouter loop\\nvertex 0 0 0\\nvertex 1 0 0\\nvertex 0 1 0\\n" \\
    ...        b"endloop\\nendfacet\\nendsolid t\\n"
    >>> stl_corners(text).tolist()
    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    """
    if is_binary(data):
        count = int.from_bytes(data[80:84], "little")
        if count == 0:
            return None
        return np.frombuffer(data, dtype=FACET, count=count, offset=84)["corners"].reshape(-1, 3).astype(np.float64)
    return _ascii_corners(data)


def is_binary(data: bytes) -> bool:
    """True when ``data`` is a binary STL: its facet count fits its length (its coordinates are float32).

    Examples
    --------
    >>> is_binary(bytes(80) + (0).to_bytes(4, "little")), is_binary(b"solid t\\nendsolid t\\n")
    (True, False)
    """
    return len(data) >= 84 and len(data) - 84 == FACET.itemsize * int.from_bytes(data[80:84], "little")


def _ascii_corners(data: bytes):
    """Corners of a single-solid ASCII STL, parsed as trimesh's ASCII reader parses them; else None."""
    try:
        text = data.decode("ascii").strip().lower()
    except UnicodeDecodeError:
        return None
    start, end = text.find("solid"), text.find("endsolid")
    if start < 0 or end < start or text.find("solid", end + len("endsolid")) >= 0:
        return None  # not one solid: trimesh makes a scene of several
    solid = text[start:end]
    lines = solid.split("vertex")[1:]
    try:
        numbers = np.fromstring(" ".join(line[: line.find("\n")] for line in lines), sep=" ", dtype=np.float64)
    except ValueError:  # text that is not numbers where corners should be: trimesh's diagnosis
        return None
    if len(numbers) < 9 or len(numbers) % 9:
        return None
    return numbers.reshape(-1, 3)


def joined_corners(corners):
    """Vertices and faces of facet corners joined at equal positions (to 1e-8 of the unit).

    Inputs
    ------
    corners : (3 m, 3) float64 ndarray
        Finite; three rows per facet.

    Outputs
    -------
    vertices : (n, 3) float64 ndarray
        The first occurrence of each position, in order of first occurrence.
    faces : (m, 3) int64 ndarray

    Examples
    --------
    Two facets sharing an edge: four vertices.

    >>> c = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    >>> v, f = joined_corners(c)
    >>> len(v), f.tolist()
    (4, [[0, 1, 2], [1, 3, 2]])
    """
    keys = np.round(corners * (10 ** MERGE_DIGITS)).astype(np.int64)
    rows = np.ascontiguousarray(keys).view(np.dtype((np.void, keys.dtype.itemsize * 3))).ravel()
    _, first, inverse = np.unique(rows, return_index=True, return_inverse=True)
    order = np.argsort(first)  # unique positions by first occurrence
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    return corners[first[order]], rank[inverse.ravel()].reshape(-1, 3)
