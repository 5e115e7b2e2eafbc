"""A vectorized z-buffer triangle rasterizer in numpy (orthographic views of a mesh).

Every triangle is tested against the pixel centres of its bounding box, all
triangles of a chunk at once; the nearest candidate per pixel wins. Neighbouring
triangles share their edges exactly, so a surface has no pinholes. 300k faces
render in about a second (benchmarks/results/thickness.txt).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Candidate pixels (triangle x bounding-box pixel pairs) handled per chunk: bounds memory.
CHUNK_CANDIDATES = 4_000_000

# Camera position direction (from the mesh centre) and screen-up vector of the named views.
NAMED_VIEWS = {
    "top": ((0, 0, 1), (0, 1, 0)),
    "bottom": ((0, 0, -1), (0, 1, 0)),
    "front": ((0, -1, 0), (0, 0, 1)),
    "back": ((0, 1, 0), (0, 0, 1)),
    "left": ((-1, 0, 0), (0, 0, 1)),
    "right": ((1, 0, 0), (0, 0, 1)),
}


@dataclass(frozen=True)
class Raster:
    """What each pixel of an image sees.

    Attributes
    ----------
    face : (h, w) int ndarray
        Index of the visible triangle, -1 for background.
    barycentric : (h, w, 3) float ndarray
        Barycentric coordinates of the pixel centre in that triangle (0 on background).
    """

    face: np.ndarray
    barycentric: np.ndarray


def view_axes(eye, up):
    """Orthonormal (right, up, forward) screen axes for a camera placed along ``eye``.

    Parameters
    ----------
    eye : (3,) array
        Direction from the object to the camera.
    up : (3,) array
        Approximate screen-up direction (made orthogonal to ``eye``).

    Returns
    -------
    (3, 3) float ndarray
        Rows: right, up, forward (forward points from the camera into the scene).

    Examples
    --------
    >>> (view_axes((0, 0, 1), (0, 1, 0)) + 0.0).round(12).tolist()
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]
    """
    forward = -np.asarray(eye, dtype=np.float64)
    forward /= np.linalg.norm(forward)
    up = np.asarray(up, dtype=np.float64)
    up = up - forward * (up @ forward)
    if np.linalg.norm(up) < 1e-9:
        raise ValueError("the up vector is parallel to the view direction")
    up /= np.linalg.norm(up)
    right = np.cross(forward, up)
    return np.stack([right, np.cross(right, forward), forward])


def project(vertices, axes, size_px, margin=0.04):
    """Screen coordinates (pixels) and depths of the vertices for one view.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    axes : (3, 3) float ndarray
        From :func:`view_axes`.
    size_px : int
        Pixels along the longer side of the image.
    margin : float
        Empty border, as a fraction of the longer side.

    Returns
    -------
    xy : (n, 2) float ndarray
        Column and row (row 0 at the top) of every vertex.
    depth : (n,) float ndarray
        Distance along the view direction (smaller is nearer).
    shape : (int, int)
        Image height and width.
    """
    screen = vertices @ axes.T
    low, high = screen[:, :2].min(axis=0), screen[:, :2].max(axis=0)
    extent = max(float((high - low).max()), 1e-12)
    scale = size_px * (1 - 2 * margin) / extent
    width, height = (np.ceil((high - low) * scale).astype(int) + 2 * int(round(margin * size_px)) + 1)
    offset = np.array([width, height]) / 2.0 - (low + high) / 2.0 * scale
    xy = np.empty((len(vertices), 2))
    xy[:, 0] = screen[:, 0] * scale + offset[0]
    xy[:, 1] = height - (screen[:, 1] * scale + offset[1])
    return xy, screen[:, 2], (int(height), int(width))


def rasterize(xy, depth, faces, shape) -> Raster:
    """Z-buffer the triangles: which triangle is nearest at every pixel centre.

    Parameters
    ----------
    xy : (n, 2) float ndarray
        Pixel coordinates of the vertices (column, row); pixel (r, c) has its centre
        at (c + 0.5, r + 0.5).
    depth : (n,) float ndarray
    faces : (m, 3) int ndarray
    shape : (int, int)
        Image height and width.

    Returns
    -------
    Raster

    Examples
    --------
    >>> xy = np.array([[0., 0], [4, 0], [0, 4]])
    >>> r = rasterize(xy, np.zeros(3), np.array([[0, 1, 2]]), (4, 4))
    >>> (r.face >= 0).astype(int).tolist()
    [[1, 1, 1, 1], [1, 1, 1, 0], [1, 1, 0, 0], [1, 0, 0, 0]]
    """
    height, width = shape
    depth_buffer = np.full(height * width, np.inf)
    face_buffer = np.full(height * width, -1, dtype=np.int64)
    bary_buffer = np.zeros((height * width, 3))
    corners = xy[faces]  # (m, 3, 2)
    low = np.clip(np.ceil(corners.min(axis=1) - 0.5), 0, [width, height]).astype(np.int64)
    high = np.clip(np.floor(corners.max(axis=1) - 0.5), -1, [width - 1, height - 1]).astype(np.int64)
    box = np.maximum(high - low + 1, 0)
    count = box[:, 0] * box[:, 1]
    ends = np.cumsum(count)
    start = 0
    while start < len(faces):
        # Largest run of faces whose candidates fit in one chunk (at least one face).
        base = ends[start - 1] if start else 0
        stop = max(int(np.searchsorted(ends, base + CHUNK_CANDIDATES, side="right")), start + 1)
        chunk = np.arange(start, min(stop, len(faces)))
        _rasterize_chunk(chunk, count, low, box, corners, depth[faces], width,
                         depth_buffer, face_buffer, bary_buffer)
        start = chunk[-1] + 1
    return Raster(face_buffer.reshape(height, width), bary_buffer.reshape(height, width, 3))


def _rasterize_chunk(chunk, count, low, box, corners, face_depth, width, depth_buffer, face_buffer, bary_buffer):
    n = count[chunk]
    if n.sum() == 0:
        return
    face = np.repeat(chunk, n)
    local = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    column = low[face, 0] + local % box[face, 0]
    row = low[face, 1] + local // box[face, 0]
    p = np.stack([column + 0.5, row + 0.5], axis=1)
    a, b, c = corners[face, 0], corners[face, 1], corners[face, 2]
    area = _edge(a, b, c)
    # Triangles seen edge-on have zero area: their weights are inf/NaN and they are dropped.
    with np.errstate(divide="ignore", invalid="ignore"):
        w0 = _edge(b, c, p) / area
        w1 = _edge(c, a, p) / area
        w2 = 1.0 - w0 - w1
        eps = -1e-9
        inside = (area != 0) & (w0 >= eps) & (w1 >= eps) & (w2 >= eps)
    face, pixel = face[inside], (row * width + column)[inside]
    bary = np.stack([w0[inside], w1[inside], w2[inside]], axis=1)
    z = (bary * face_depth[face]).sum(axis=1)
    nearest_first = np.lexsort((z, pixel))
    pixel, z = pixel[nearest_first], z[nearest_first]
    first = np.ones(len(pixel), dtype=bool)
    first[1:] = pixel[1:] != pixel[:-1]
    winners = nearest_first[first]
    pixel, z = pixel[first], z[first]
    closer = z < depth_buffer[pixel]
    pixel, winners = pixel[closer], winners[closer]
    depth_buffer[pixel] = z[closer]
    face_buffer[pixel] = face[winners]
    bary_buffer[pixel] = bary[winners]


def _edge(a, b, p):
    """Twice the signed area of triangle (a, b, p), for (k, 2) arrays."""
    return (b[:, 0] - a[:, 0]) * (p[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (p[:, 0] - a[:, 0])
