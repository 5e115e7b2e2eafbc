"""A shaded, orthographic view of a mesh coloured by a per-vertex field (a thickness map).

Cameras (:func:`auto_view`, :func:`view_camera`), colours (:func:`field_colors`, :func:`value_range`,
:func:`extend_of`) and the rendered views (:func:`render_views`).
Method: docs/methods/render-map.md#the-figure

References
----------
Ateshian GA, Soslowsky LJ, Mow VC (1991). Quantitation of articular surface topography and
cartilage thickness in knee joints using stereophotogrammetry. J Biomech 24(8):761-776, Fig. 6.

Grabner M, Trobin W, Rüther M, Bischof H, Wozelka R, Millington S, Jammernegg A (2007). Measurement of
human cartilage geometry. Institute for Computer Graphics and Vision, TU Graz; Fig. 11.
"""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.areas import triangle_normals
from cartpipe.geometry.raster.zbuffer import NAMED_VIEWS, pixels_per_unit, project, rasterize, view_axes
from cartpipe.geometry.vertex_geometry import vertex_normals

NO_VALUE_RGB = np.array([199, 199, 199], dtype=np.uint8)
BACKGROUND_RGB = np.array([255, 255, 255], dtype=np.uint8)
# Lambert shading keeps this much light on surfaces seen edge-on, so colours stay readable.
AMBIENT = 0.35
VIEW_NAMES = ("auto",) + tuple(NAMED_VIEWS)


def auto_view(vertices, faces, values, face_normals=None):
    """A camera that looks straight at the part of the mesh that has values.

    The eye is along the area-weighted mean normal of the faces whose three
    vertices have a finite value (all faces when none do); the longest extent of
    those faces across the view runs horizontally.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    values : (n,) float ndarray
        NaN where there is no value.
    face_normals : (m, 3) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_normals` of the faces, when the caller has them
        (``mesh.face_normal_vectors``).

    Returns
    -------
    eye, up : (3,) float ndarray
        Unit direction from the mesh to the camera, and the screen's up direction.

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [2, 0, 0], [0, 1, 0]])
    >>> eye, up = auto_view(v, np.array([[0, 1, 2]]), np.ones(3))
    >>> eye.tolist(), bool(abs(up @ eye) < 1e-12)
    ([0.0, 0.0, 1.0], True)
    """
    face_normal = triangle_normals(vertices, faces) if face_normals is None else face_normals
    valued = np.isfinite(values[faces]).all(axis=1)
    selected = valued if valued.any() else np.ones(len(faces), dtype=bool)
    eye = face_normal[selected].sum(axis=0)
    if np.linalg.norm(eye) < 1e-12 * max(np.abs(face_normal).sum(), 1e-300):
        eye = np.array([0.0, 0.0, 1.0])  # a closed surface has no mean normal
    eye = eye / np.linalg.norm(eye)
    # The selected faces' vertices in increasing order (as np.unique gives them), without a sort.
    points = vertices[np.flatnonzero(np.bincount(faces[selected].ravel(), minlength=len(vertices)))]
    centred = points - points.mean(axis=0)
    centred -= np.outer(centred @ eye, eye)
    _, _, axes = np.linalg.svd(centred, full_matrices=False)
    right = axes[0]
    up = np.cross(-eye, right)
    return eye, up


def field_colors(values, table, low, high) -> np.ndarray:
    """RGB colour of every value of a scalar field: entry floor(256 x) of ``table`` at x = (v - low) / (high - low).

    Values outside [low, high] take the end colours (the colour bar's extend arrows
    say so); NaN is :data:`NO_VALUE_RGB`.

    Parameters
    ----------
    values : (n,) float array_like
    table : (256, 3) uint8 ndarray
        A colour map (:func:`cartpipe.geometry.raster.colormaps.lookup_table`).
    low, high : float
        Values at the two ends of ``table``.

    Returns
    -------
    (n, 3) uint8 ndarray

    Examples
    --------
    >>> table = np.arange(256, dtype=np.uint8)[:, None].repeat(3, axis=1)
    >>> field_colors(np.array([-1.0, 0.0, 0.5, 1.0, np.nan]), table, 0.0, 1.0)[:, 0].tolist()
    [0, 0, 128, 255, 199]
    """
    values = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(values)
    with np.errstate(invalid="ignore"):
        position = np.where(finite, (values - low) / (high - low), 0.0)
    index = np.clip(np.floor(position * 256.0), 0, 255).astype(np.intp)
    rgb = table[index]
    rgb[~finite] = NO_VALUE_RGB
    return rgb


def view_camera(vertices, faces, values, view, face_normals=None):
    """The camera of a view.

    Parameters
    ----------
    vertices, faces, values
        As for :func:`auto_view` (used by ``auto`` only).
    view : str or (eye, up)
        A name of :data:`VIEW_NAMES`, or an explicit camera (returned as it is).
    face_normals : (m, 3) float ndarray, optional
        As for :func:`auto_view`.

    Returns
    -------
    eye, up : (3,) array_like

    Examples
    --------
    >>> view_camera(None, None, None, "top")
    ((0, 0, 1), (0, 1, 0))
    """
    if isinstance(view, str) and view == "auto":
        return auto_view(vertices, faces, values, face_normals)
    if isinstance(view, str):
        return NAMED_VIEWS[view]
    return view


def render_view(vertices, faces, values, normals, view, size_px, table, low, high, scale=None):
    """Shaded RGB image of one view of the mesh coloured by ``values``.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    values : (n,) float ndarray
        NaN where there is no value (drawn grey).
    normals : (n, 3) float ndarray
        Unit vertex normals, for the shading.
    view : str or (eye, up)
        A name of :data:`VIEW_NAMES` or an explicit camera.
    size_px : int
        Pixels along the longer side.
    table : (256, 3) uint8 ndarray
        The colour map (:func:`cartpipe.geometry.raster.colormaps.lookup_table`).
    low, high : float
        Values at the ends of the colour map.
    scale : float, optional
        Pixels per mm (default: the mesh fills ``size_px``).

    Returns
    -------
    image : (h, w, 3) uint8 ndarray
        White background.
    pixels_per_mm : float
        The image's scale (orthographic: the same everywhere).

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    >>> f = np.array([[0, 1, 2], [0, 2, 3]])
    >>> table = np.zeros((256, 3), np.uint8)
    >>> image, scale = render_view(v, f, v[:, 0], np.tile([0., 0, 1], (4, 1)), "top", 50, table, 0.0, 1.0)
    >>> image.shape, round(scale, 6), image[25, 25].tolist()
    ((51, 51, 3), 46.0, [0, 0, 0])
    """
    axes = view_axes(*view_camera(vertices, faces, values, view))
    if scale is None:
        scale = pixels_per_unit(vertices, axes, size_px)
    xy, depth, shape = project(vertices, axes, size_px, scale=scale)
    raster = rasterize(xy, depth, faces, shape)
    covered = np.flatnonzero(raster.face.ravel() >= 0)
    winner = raster.face.ravel()[covered]
    # Values and the cosine to the view are interpolated as scalars (Gouraud): the same
    # picture as interpolating normals to within a few grey levels, at a third of the work.
    winner_faces = np.asarray(faces)[winner]
    corner_values = values[winner_faces]                       # (k, 3); NaN if a corner has none
    corner_cosines = (normals @ axes[2])[winner_faces]
    pixel_value = np.einsum("ij,ij->i", corner_values, raster.weights)
    pixel_cosine = np.einsum("ij,ij->i", corner_cosines, raster.weights)
    light = (AMBIENT + (1 - AMBIENT) * np.minimum(np.abs(pixel_cosine), 1.0)).astype(np.float32)
    image = np.empty(shape + (3,), dtype=np.uint8)
    image[...] = BACKGROUND_RGB
    shaded = field_colors(pixel_value, table, low, high) * light[:, None] + np.float32(0.5)
    image.reshape(-1, 3)[covered] = shaded.astype(np.uint8)
    return image, scale


def value_range(values, vmin, vmax):
    """The colour range: the given bounds, else 0 (or the minimum, if negative) to the 99th percentile.

    Parameters
    ----------
    values : (n,) float ndarray
        NaN where there is no value (ignored).
    vmin, vmax : float or None
        Fixed ends (to compare specimens), or None for the default.

    Returns
    -------
    low, high : float
        ``high > low`` (an empty or constant field gets a range one unit wide).

    Examples
    --------
    >>> value_range(np.array([1.0, 2.0, np.nan]), None, None)
    (0.0, 1.99)
    >>> value_range(np.array([-1.0, 2.0]), None, -5.0)
    (-1.0, 0.0)
    """
    finite = values[np.isfinite(values)]
    if vmin is None:
        vmin = min(0.0, float(finite.min())) if finite.size else 0.0
    if vmax is None:
        vmax = float(np.percentile(finite, 99)) if finite.size else 1.0
    if not vmax > vmin:
        vmax = vmin + 1.0
    return float(vmin), float(vmax)


def extend_of(values, low, high) -> str:
    """Which ends of the colour range clip values: ``neither``, ``min``, ``max`` or ``both`` (matplotlib's words).

    Parameters
    ----------
    values : (n,) float ndarray
        NaN where there is no value (ignored).
    low, high : float
        The colour range.

    Returns
    -------
    {"neither", "min", "max", "both"}

    Examples
    --------
    >>> extend_of(np.array([0.5, 3.0, np.nan]), 0.0, 2.0)
    'max'
    """
    finite = values[np.isfinite(values)]
    below, above = bool((finite < low).any()), bool((finite > high).any())
    return {(False, False): "neither", (True, False): "min", (False, True): "max", (True, True): "both"}[below, above]




def render_views(vertices, faces, values, views, size_px, table, low, high, face_normals=None):
    """The views of a field map, all at one scale so that they compare: the largest fills ``size_px``.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    values : (n,) float ndarray
        NaN where there is no value.
    views : list of (str or (eye, up))
        Names of :data:`VIEW_NAMES` or explicit cameras.
    size_px : int
        Pixels along the longer side of the largest view.
    table : (256, 3) uint8 ndarray
    low, high : float
        Values at the ends of the colour map.
    face_normals : (m, 3) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_normals` of the faces, when the caller has them
        (``mesh.face_normal_vectors``).

    Returns
    -------
    images : list of (h, w, 3) uint8 ndarray
    pixels_per_mm : float
        The scale of every image.

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]])
    >>> f = np.array([[0, 1, 2], [0, 2, 3]])
    >>> images, scale = render_views(v, f, v[:, 0], ["top", "front"], 40, np.zeros((256, 3), np.uint8), 0.0, 1.0)
    >>> [image.shape[:2] for image in images], round(scale, 6)
    ([(24, 42), (5, 42)], 18.4)
    """
    face_normals = triangle_normals(vertices, faces) if face_normals is None else face_normals
    normals = vertex_normals(vertices, faces, face_normals)
    cameras = [view_camera(vertices, faces, values, view, face_normals) for view in views]
    scale = min(pixels_per_unit(vertices, view_axes(*camera), size_px) for camera in cameras)
    images = [render_view(vertices, faces, values, normals, camera, size_px, table, low, high, scale=scale)[0]
              for camera in cameras]
    return images, scale
