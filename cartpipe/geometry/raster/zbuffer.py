"""A vectorized z-buffer triangle rasterizer in numpy (orthographic views of a mesh).

Every triangle is tested against the pixel centres of its rows, all triangles of
a chunk at once (see :func:`rasterize`); the nearest candidate per pixel wins.
Neighbouring triangles share their edges exactly, so a surface has no pinholes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Candidate pixels (triangle x pixel pairs) per chunk: bounds memory, and small chunks stay in cache.
CHUNK_CANDIDATES = 200_000
# Triangles are drawn front to back in this many batches, each culled against the ones before.
DEPTH_BATCHES = 4
# Side, in pixels, of the blocks whose farthest depth that culling compares against.
TILE = 8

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
    weights : (k, 3) float ndarray
        Barycentric coordinates of the centres of the k covered pixels (``face >= 0``,
        in row-major order) in their triangles.

    Examples
    --------
    >>> raster = Raster(np.array([[0, -1]]), np.array([[0.2, 0.3, 0.5]]))
    >>> raster.barycentric.tolist()
    [[[0.2, 0.3, 0.5], [0.0, 0.0, 0.0]]]
    """

    face: np.ndarray
    weights: np.ndarray

    @property
    def barycentric(self) -> np.ndarray:
        """(h, w, 3) barycentric coordinates of every pixel centre (0 on background)."""
        full = np.zeros(self.face.shape + (3,))
        full[self.face >= 0] = self.weights
        return full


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


def project(vertices, axes, size_px, margin=0.04, scale=None):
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
    scale : float, optional
        Pixels per mesh unit (default: :func:`pixels_per_unit`, the mesh fills the
        image); give a smaller one to draw several views at the same scale.

    Returns
    -------
    xy : (n, 2) float ndarray
        Column and row (row 0 at the top) of every vertex.
    depth : (n,) float ndarray
        Distance along the view direction (smaller is nearer).
    shape : (int, int)
        Image height and width.

    Examples
    --------
    >>> xy, depth, shape = project(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]), view_axes((0, 0, 1), (0, 1, 0)), 100)
    >>> shape, xy.round(3).tolist()
    ((101, 101), [[4.5, 96.5], [96.5, 96.5], [4.5, 4.5]])
    """
    screen = vertices @ axes.T
    low, high = screen[:, :2].min(axis=0), screen[:, :2].max(axis=0)
    if scale is None:
        scale = pixels_per_unit(vertices, axes, size_px, margin)
    width, height = (np.ceil((high - low) * scale).astype(int) + 2 * int(round(margin * size_px)) + 1)
    offset = np.array([width, height]) / 2.0 - (low + high) / 2.0 * scale
    xy = np.empty((len(vertices), 2))
    xy[:, 0] = screen[:, 0] * scale + offset[0]
    xy[:, 1] = height - (screen[:, 1] * scale + offset[1])
    return xy, screen[:, 2], (int(height), int(width))


def pixels_per_unit(vertices, axes, size_px, margin=0.04) -> float:
    """Pixels per mesh unit (mm) of :func:`project`'s image: the longer side fills ``size_px`` less the margins.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    axes : (3, 3) float ndarray
        From :func:`view_axes`.
    size_px : int
    margin : float
        Empty border, as a fraction of ``size_px``.

    Returns
    -------
    float

    Examples
    --------
    >>> pixels_per_unit(np.array([[0., 0, 0], [10, 0, 0]]), view_axes((0, 0, 1), (0, 1, 0)), 100)
    9.2
    """
    screen = vertices @ axes[:2].T
    extent = max(float(np.ptp(screen, axis=0).max()), 1e-12)
    return size_px * (1 - 2 * margin) / extent


def rasterize(xy, depth, faces, shape) -> Raster:
    """Z-buffer the triangles: which triangle is nearest at every pixel centre.

    Each triangle's barycentric weights and depth are affine in the pixel position,
    so per triangle and pixel row the weights are one multiply-add per pixel, and
    the pixels where all three are >= 0 form one run whose ends are found by
    division. Only that run (widened by a pixel each side, against rounding) is
    tested, all rows of all triangles at once; the nearest candidate per pixel wins
    (``np.minimum.at``). Neighbouring triangles share their edges exactly, so a
    surface has no pinholes.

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
    faces = np.asarray(faces)
    planes = _barycentric_planes(xy, depth, faces)
    a, b, c = xy[faces[:, 0]], xy[faces[:, 1]], xy[faces[:, 2]]
    low = np.clip(np.ceil(np.minimum(np.minimum(a, b), c) - 0.5), 0, [width, height]).astype(np.int64)
    high = np.clip(np.floor(np.maximum(np.maximum(a, b), c) - 0.5), -1, [width - 1, height - 1]).astype(np.int64)
    # Triangles seen edge-on have zero area (no plane) and cover no pixel.
    on_screen = planes.valid & (high >= low).all(axis=1)
    za, zb, zc = depth[faces[:, 0]], depth[faces[:, 1]], depth[faces[:, 2]]
    nearest = np.minimum(np.minimum(za, zb), zc)
    order = np.flatnonzero(on_screen)
    order = order[np.argsort(nearest[order], kind="stable")]
    # The buffers are padded to whole TILE x TILE blocks (rows of ``stride`` pixels) for _hidden.
    stride = -(-width // TILE) * TILE
    depth_buffer = np.full(-(-height // TILE) * TILE * stride, np.inf)
    face_buffer = np.full(len(depth_buffer), -1, dtype=np.int64)
    # Front to back in batches: a triangle behind everything already drawn over its
    # bounding box (the back of a closed bone) is skipped without testing its pixels.
    for k, batch in enumerate(np.array_split(order, DEPTH_BATCHES)):
        if k:
            batch = batch[~_hidden(batch, low, high, nearest, depth_buffer, stride)]
        _rasterize_faces(planes, batch, low[batch, 1], high[batch, 1], width, stride, depth_buffer, face_buffer)
    face_buffer = face_buffer.reshape(-1, stride)[:height, :width].ravel()
    covered = np.flatnonzero(face_buffer >= 0)
    winner = face_buffer[covered]
    px, py = covered % width + 0.5, covered // width + 0.5
    weights = np.empty((len(covered), 3))
    weights[:, 0] = planes.a[0][winner] * px + planes.b[0][winner] * py + planes.c[0][winner]
    weights[:, 1] = planes.a[1][winner] * px + planes.b[1][winner] * py + planes.c[1][winner]
    weights[:, 2] = 1.0 - weights[:, 0] - weights[:, 1]
    return Raster(face_buffer.reshape(height, width), weights)


def _rasterize_faces(planes, face, row_low, row_high, width, stride, depth_buffer, face_buffer):
    """Draw triangles ``face`` (rows ``row_low`` .. ``row_high`` each) into the buffers, chunk by chunk."""
    rows = np.maximum(row_high - row_low + 1, 0)
    pair_face = np.repeat(face, rows)
    row = np.repeat(row_low, rows) + np.arange(len(pair_face)) - np.repeat(np.cumsum(rows) - rows, rows)
    first, last = _row_runs(planes, pair_face, row + 0.5, width)
    count = np.maximum(last - first + 1, 0)
    ends = np.cumsum(count)
    start = 0
    while start < len(pair_face):
        # Largest run of (triangle, row) pairs whose pixels fit in one chunk (at least one pair).
        base = ends[start - 1] if start else 0
        stop = min(max(int(np.searchsorted(ends, base + CHUNK_CANDIDATES, side="right")), start + 1), len(pair_face))
        pairs = slice(start, stop)
        _rasterize_runs(planes, pair_face[pairs], row[pairs], first[pairs], count[pairs], stride,
                        depth_buffer, face_buffer)
        start = stop


def _hidden(face, low, high, nearest, depth_buffer, stride):
    """Triangles whose nearest corner is behind every pixel drawn so far in their bounding box.

    The test uses the farthest depth of each TILE x TILE block of pixels (infinite where
    a pixel is still empty), for triangles whose box spans at most 2 x 2 blocks; larger
    triangles are never skipped. Exact: a skipped triangle would have lost every pixel.
    """
    blocks = depth_buffer.reshape(-1, TILE, stride // TILE, TILE)
    farthest = blocks.max(axis=3).max(axis=1)
    first, last = low[face] // TILE, high[face] // TILE          # (k, 2): tile column, tile row
    small = ((last - first) <= 1).all(axis=1)
    behind = np.maximum(np.maximum(farthest[first[:, 1], first[:, 0]], farthest[first[:, 1], last[:, 0]]),
                        np.maximum(farthest[last[:, 1], first[:, 0]], farthest[last[:, 1], last[:, 0]]))
    return small & (nearest[face] > behind)


@dataclass(frozen=True)
class _Planes:
    """Per triangle, w = a * x + b * y + c on screen for the weights w0, w1 and for the depth (rows 0, 1, 2 of (3, m)).

    One contiguous row per quantity: the passes gather one of them for many triangles at a time.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    valid: np.ndarray


def _barycentric_planes(xy, depth, faces):
    corners = [np.ascontiguousarray(faces[:, k]) for k in range(3)]
    x, y = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
    (xa, xb, xc), (ya, yb, yc) = (x[k] for k in corners), (y[k] for k in corners)
    area = (xb - xa) * (yc - ya) - (yb - ya) * (xc - xa)
    valid = area != 0
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse = np.where(valid, 1.0 / area, 0.0)
    # w0 from edge b->c, w1 from edge c->a: edge(i, j, p) = (xj - xi)(py - yi) - (yj - yi)(px - xi).
    a = np.empty((3, len(faces)))
    b = np.empty((3, len(faces)))
    c = np.empty((3, len(faces)))
    for k, (xi, yi, xj, yj) in enumerate(((xb, yb, xc, yc), (xc, yc, xa, ya))):
        rise, run = yj - yi, xj - xi
        np.multiply(-rise, inverse, out=a[k])
        np.multiply(run, inverse, out=b[k])
        np.multiply(rise * xi - run * yi, inverse, out=c[k])
    za, zb, zc = (depth[k] for k in corners)
    # z = w0 za + w1 zb + (1 - w0 - w1) zc is affine too.
    from_a, from_b = za - zc, zb - zc
    a[2] = a[0] * from_a + a[1] * from_b
    b[2] = b[0] * from_a + b[1] * from_b
    c[2] = c[0] * from_a + c[1] * from_b + zc
    return _Planes(a, b, c, valid)


INSIDE_TOLERANCE = -1e-9


def _row_runs(planes, face, y, width):
    """First and last column whose centre may be inside ``face`` on the row at height ``y``, widened by one."""
    low = np.zeros(len(face))
    high = np.full(len(face), float(width))
    slope_0, slope_1 = planes.a[0][face], planes.a[1][face]
    offset_0 = planes.b[0][face] * y + planes.c[0][face]
    offset_1 = planes.b[1][face] * y + planes.c[1][face]
    # w2 = 1 - w0 - w1.
    for slope, offset in ((slope_0, offset_0), (slope_1, offset_1), (-slope_0 - slope_1, 1.0 - offset_0 - offset_1)):
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = (INSIDE_TOLERANCE - offset) / slope
        low = np.maximum(low, np.where(slope > 0, bound, -np.inf))
        high = np.minimum(high, np.where(slope < 0, bound, np.inf))
        high = np.where((slope == 0) & (offset < INSIDE_TOLERANCE), -1.0, high)
    first = np.clip(np.ceil(low - 0.5) - 1, 0, width).astype(np.int64)
    last = np.clip(np.floor(high - 0.5) + 1, -1, width - 1).astype(np.int64)
    return first, last


def _rasterize_runs(planes, face, row, first, count, stride, depth_buffer, face_buffer):
    if count.sum() == 0:
        return
    pair = np.repeat(np.arange(len(face)), count)
    column = np.arange(len(pair)) + (first - (np.cumsum(count) - count))[pair]
    x = column + 0.5
    y = row + 0.5
    w0 = planes.a[0][face][pair] * x + (planes.b[0][face] * y + planes.c[0][face])[pair]
    w1 = planes.a[1][face][pair] * x + (planes.b[1][face] * y + planes.c[1][face])[pair]
    inside = (w0 >= INSIDE_TOLERANCE) & (w1 >= INSIDE_TOLERANCE) & (1.0 - w0 - w1 >= INSIDE_TOLERANCE)
    pair, x = pair[inside], x[inside]
    z = planes.a[2][face][pair] * x + (planes.b[2][face] * y + planes.c[2][face])[pair]
    pixel = (row * stride)[pair] + column[inside]
    np.minimum.at(depth_buffer, pixel, z)
    # On equal depth the later triangle wins, in one chunk as across chunks (assignment is in order).
    nearest = z == depth_buffer[pixel]
    face_buffer[pixel[nearest]] = face[pair[nearest]]
