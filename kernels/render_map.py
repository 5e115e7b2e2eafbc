"""``render_map``: a figure of a per-vertex field on the mesh, like Grabner et al. 2007 Fig. 11.

The triangles are z-buffered by the numpy rasterizer in :mod:`cartpipe.geometry.raster`;
the figure (views, scale bars, colour bar with extend arrows, a no-value legend and
a title naming the specimen and its median) is laid out in points and written as
PNG, PDF or SVG by :mod:`cartpipe.geometry.figure`. Nothing here imports matplotlib:
its import alone took longer than the whole map may (0.3 s for 50k faces).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.meshio import atomic_write
from cartpipe.geometry.colormaps import lookup_table
from cartpipe.geometry.figure import FORMATS, Figure, nice_ticks, text_width, tick_labels
from cartpipe.geometry.vertex_geometry import vertex_areas, vertex_normals
from cartpipe.geometry.raster import NAMED_VIEWS, pixels_per_unit, project, rasterize, view_axes
from cartpipe.stats.field_statistics import field_statistics
from cartpipe.kernels._support import vertex_scalar_field

NO_VALUE_RGB = np.array([199, 199, 199], dtype=np.uint8)
BACKGROUND_RGB = np.array([255, 255, 255], dtype=np.uint8)
# Lambert shading keeps this much light on surfaces seen edge-on, so colours stay readable.
AMBIENT = 0.35
VIEW_NAMES = ("auto",) + tuple(NAMED_VIEWS)
# Layout, in points (1/72 inch).
MARGIN = 8.0
GAP = 8.0
TITLE_SIZE, SUBTITLE_SIZE, LABEL_SIZE, TICK_SIZE = 9.0, 8.0, 8.0, 7.0
BAR_WIDTH = 9.0
# Room for text measured in one font and shown in another (SVG viewers pick their own).
TEXT_ROOM = 1.04


def auto_view(vertices, faces, values):
    """A camera that looks straight at the part of the mesh that has values.

    The eye is along the area-weighted mean normal of the faces whose three
    vertices have a finite value (all faces when none do); the longest extent of
    those faces across the view runs horizontally.

    Returns
    -------
    eye, up : (3,) float ndarray
    """
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    face_normal = np.cross(b - a, c - a)
    valued = np.isfinite(values[faces]).all(axis=1)
    selected = valued if valued.any() else np.ones(len(faces), dtype=bool)
    eye = face_normal[selected].sum(axis=0)
    if np.linalg.norm(eye) < 1e-12 * max(np.abs(face_normal).sum(), 1e-300):
        eye = np.array([0.0, 0.0, 1.0])  # a closed surface has no mean normal
    eye = eye / np.linalg.norm(eye)
    points = vertices[np.unique(faces[selected])]
    centred = points - points.mean(axis=0)
    centred -= np.outer(centred @ eye, eye)
    _, _, axes = np.linalg.svd(centred, full_matrices=False)
    right = axes[0]
    up = np.cross(-eye, right)
    return eye, up


def field_colors(values, table, low, high) -> np.ndarray:
    """(n, 3) uint8 RGB of a scalar field: entry floor(256 x) of ``table`` at x = (v - low) / (high - low).

    Values outside [low, high] take the end colours (the colour bar's extend arrows
    say so); NaN is :data:`NO_VALUE_RGB`.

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


def view_camera(vertices, faces, values, view):
    """(eye, up) of a view: a name of :data:`VIEW_NAMES` or an explicit (eye, up) pair."""
    if isinstance(view, str) and view == "auto":
        return auto_view(vertices, faces, values)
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
        The colour map (:func:`cartpipe.kernels._colormaps.lookup_table`).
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
    corner_values = values[faces][winner]                      # (k, 3); NaN if a corner has none
    corner_cosines = (normals @ axes[2])[faces][winner]
    pixel_value = np.einsum("ij,ij->i", corner_values, raster.weights)
    pixel_cosine = np.einsum("ij,ij->i", corner_cosines, raster.weights)
    light = (AMBIENT + (1 - AMBIENT) * np.minimum(np.abs(pixel_cosine), 1.0)).astype(np.float32)
    image = np.empty(shape + (3,), dtype=np.uint8)
    image[...] = BACKGROUND_RGB
    shaded = field_colors(pixel_value, table, low, high) * light[:, None] + np.float32(0.5)
    image.reshape(-1, 3)[covered] = shaded.astype(np.uint8)
    return image, scale


def value_range(values, vmin, vmax):
    """The colour range: the given bounds, else 0 (or the minimum, if negative) to the 99th percentile."""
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

    Examples
    --------
    >>> extend_of(np.array([0.5, 3.0, np.nan]), 0.0, 2.0)
    'max'
    """
    finite = values[np.isfinite(values)]
    below, above = bool((finite < low).any()), bool((finite > high).any())
    return {(False, False): "neither", (True, False): "min", (False, True): "max", (True, True): "both"}[below, above]


def scale_bar_mm(view_width_mm: float) -> float:
    """A round length (1, 2 or 5 x 10^k mm) of at most a third of the view's width.

    Examples
    --------
    >>> scale_bar_mm(50.0), scale_bar_mm(7.0)
    (10.0, 2.0)
    """
    target = view_width_mm / 3.0
    power = 10.0 ** math.floor(math.log10(target))
    return max(m * power for m in (1, 2, 5) if m * power <= target * (1 + 1e-9))


def map_figure(images, scales, view_labels, *, table, low, high, extend, field_label, title, subtitle,
               no_value, dpi) -> Figure:
    """Lay out views side by side with a scale bar, a colour bar and a legend, under a two-line title.

    Parameters
    ----------
    images : list of (h, w, 3) uint8 ndarray
    scales : list of float
        Pixels per mm of each image (all equal: one scale bar, else one per view).
    view_labels : list of str
        Shown above each view ("" for none).
    table : (256, 3) uint8 ndarray
    low, high : float
    extend : {"neither", "min", "max", "both"}
        Ends of the colour bar drawn as arrows (values beyond them are clipped).
    field_label, title, subtitle : str
    no_value : str
        Legend text for the grey no-value areas ("": the map has none, no legend entry).
    dpi : int
        Pixels per inch of the images, which fixes their size on the page.

    Returns
    -------
    Figure
    """
    point = 72.0 / dpi
    figure = Figure(0.0, 0.0)
    top = MARGIN + TITLE_SIZE + SUBTITLE_SIZE * 1.4 + 6.0
    if any(view_labels):
        top += LABEL_SIZE * 1.4
    x = MARGIN
    view_height = max(image.shape[0] for image in images) * point
    bottom = top + view_height
    # Views at one scale share one scale bar, under the first.
    shared = np.allclose(scales, scales[0], rtol=1e-9)
    for index, (image, scale, label) in enumerate(zip(images, scales, view_labels)):
        width, height = image.shape[1] * point, image.shape[0] * point
        y = top + (view_height - height) / 2
        figure.image(x, y, width, height, image)
        if label:
            figure.text(x + width / 2, top - 4.0, label, LABEL_SIZE, anchor="middle")
        if shared and index:
            x += width + GAP
            continue
        length_mm = scale_bar_mm(image.shape[1] / scale)
        bar = length_mm * scale * point
        bar_y = top + view_height + 6.0
        figure.line(x + 2, bar_y, x + 2 + bar, bar_y, line_width=1.0)
        for end in (x + 2, x + 2 + bar):
            figure.line(end, bar_y - 2.0, end, bar_y + 2.0, line_width=0.6)
        figure.text(x + 2 + bar / 2, bar_y + 3.0 + TICK_SIZE, f"{length_mm:g} mm", TICK_SIZE, anchor="middle")
        bottom = max(bottom, bar_y + 4.0 + TICK_SIZE * 1.3)
        x += width + GAP
    # Colour bar: as tall as the views less room for the arrows and the legend.
    arrow = BAR_WIDTH * 1.2
    legend_room = (BAR_WIDTH + 8.0) if no_value else 0.0
    bar_x = x + 6.0
    bar_top = top + arrow
    bar_height = max(view_height - 2 * arrow - legend_room, 40.0)
    bar_bottom = bar_top + bar_height
    gradient = table[::-1][:, None, :]
    figure.image(bar_x, bar_top, BAR_WIDTH, bar_height, gradient)
    outline = [(bar_x, bar_top), (bar_x, bar_bottom)]
    if extend in ("min", "both"):
        apex = (bar_x + BAR_WIDTH / 2, bar_bottom + arrow)
        figure.polygon([(bar_x, bar_bottom), apex, (bar_x + BAR_WIDTH, bar_bottom)], fill=tuple(map(int, table[0])))
        outline.append(apex)
    outline.append((bar_x + BAR_WIDTH, bar_bottom))
    outline.append((bar_x + BAR_WIDTH, bar_top))
    if extend in ("max", "both"):
        apex = (bar_x + BAR_WIDTH / 2, bar_top - arrow)
        figure.polygon([(bar_x, bar_top), apex, (bar_x + BAR_WIDTH, bar_top)], fill=tuple(map(int, table[-1])))
        outline.append(apex)
    figure.polygon(outline, stroke=(0, 0, 0), line_width=0.6)
    ticks = nice_ticks(low, high)
    labels = tick_labels(ticks)
    label_x = bar_x + BAR_WIDTH + 2.5 + 2.0
    for tick, label in zip(ticks, labels):
        y = bar_bottom - (tick - low) / (high - low) * bar_height
        figure.line(bar_x + BAR_WIDTH, y, bar_x + BAR_WIDTH + 2.5, y, line_width=0.6)
        figure.text(label_x, y + TICK_SIZE * 0.36, label, TICK_SIZE)
    widest_tick = max(text_width(label, TICK_SIZE) for label in labels) * TEXT_ROOM
    field_x = label_x + widest_tick + 4.0 + LABEL_SIZE * 0.8
    figure.text(field_x, (bar_top + bar_bottom) / 2, field_label, LABEL_SIZE, anchor="middle", rotate=90)
    right = field_x + 2.0
    if no_value:
        legend_y = bar_bottom + (arrow if extend in ("min", "both") else 0.0) + 8.0
        figure.rect(bar_x, legend_y, BAR_WIDTH, BAR_WIDTH, fill=tuple(map(int, NO_VALUE_RGB)), stroke=(0, 0, 0),
                    line_width=0.6)
        figure.text(bar_x + BAR_WIDTH + 4.0, legend_y + BAR_WIDTH * 0.5 + TICK_SIZE * 0.36, no_value, TICK_SIZE)
        right = max(right, bar_x + BAR_WIDTH + 4.0 + text_width(no_value, TICK_SIZE) * TEXT_ROOM)
        bottom = max(bottom, legend_y + BAR_WIDTH + 2.0)
    figure.text(MARGIN, MARGIN + TITLE_SIZE, title, TITLE_SIZE, bold=True)
    figure.text(MARGIN, MARGIN + TITLE_SIZE + SUBTITLE_SIZE * 1.4, subtitle, SUBTITLE_SIZE)
    title_right = MARGIN + TEXT_ROOM * max(text_width(title, TITLE_SIZE, bold=True),
                                            text_width(subtitle, SUBTITLE_SIZE))
    figure.width = max(right, title_right) + MARGIN
    figure.height = bottom + MARGIN
    return figure


@kernel(
    "render_map",
    pops=[Input("mesh", description="mesh carrying the per-vertex field to show")],
    pushes=[Output("mesh", like="mesh", adds_fields=("color",),
                   description="the same mesh with vertex field `color` (RGBA uint8) for the saved PLY")],
    params=[
        Param("field", str, "thickness", description="per-vertex field to show"),
        Param("path", "path", "thickness_map.png",
              description="figure to write, relative to --out: .png, or .pdf / .svg for a vector figure",
              writes=True),
        Param("views", list, ["auto"], description=f"views side by side, each one of {', '.join(VIEW_NAMES)}"),
        Param("vmin", float, None, description="value at the low end of the colour bar (default 0, or the min)"),
        Param("vmax", float, None, description="value at the high end (default: the 99th percentile)"),
        Param("colormap", str, "viridis", description="colormap name (viridis, turbo, jet, gray, coolwarm... "
                                                      "any matplotlib name; `_r` reverses)"),
        Param("unit", str, "mm", description="unit shown on the colour bar"),
        Param("size_px", int, 800, description="pixels along the longer side of each view", min=64, max=4000),
        Param("dpi", int, 300, description="pixels per inch: sets the printed size of the views "
                                           "(800 px at 300 dpi: 68 mm wide) against the text", min=50, max=2400),
        Param("weighting", str, "area", description="median in the title: area-weighted, as thickness_stats "
                                                    "reports by default, or per vertex", choices=("area", "vertex")),
        Param("title", str, "", description="first title line (default: the specimen, from the input file names)"),
    ],
)
def render_map(ctx, mesh, *, field, path, views, vmin, vmax, colormap, unit, size_px, dpi, weighting, title):
    """Draw a colour map of a per-vertex field (thickness in mm) and colour the mesh with it.

    Writes a figure with one shaded, orthographic view per entry of ``views``, all
    at the same scale (the largest fills ``size_px``), each with a scale bar, and a colour bar with the field name and unit, like the
    thickness maps of Ateshian et al. (1991, Fig. 6) and Grabner et al. (2007,
    Fig. 11). The file name picks the format: ``.png`` (at ``dpi``), or ``.pdf`` /
    ``.svg``, vector figures whose text and colour bar stay editable and whose views
    are embedded images at ``dpi``. The title names the specimen (the common part of
    the input file names, or their folder) and the field's median, area-weighted
    like ``thickness_stats`` reports it (``weighting: vertex`` for the plain one).
    Vertices without a value (NaN: rays that missed) are grey, with a legend entry
    giving their share. Look at the picture before trusting the
    numbers: registration errors, inverted normals and rim artefacts show at once.

    Views: ``auto`` looks straight at the part of the surface that has values (along
    its mean normal); ``top``/``bottom`` look along -z/+z, ``front``/``back`` along
    +y/-y, ``left``/``right`` along +x/-x of the mesh coordinates. The colour range
    defaults to 0 (or the minimum, if negative) .. 99th percentile, so a few rim
    outliers do not wash out the map; values beyond the range take the end colours
    and the colour bar gets an arrow at that end. Fix ``vmin``/``vmax`` to compare
    specimens.

    The mesh is pushed back with the vertex field ``color`` (RGBA, uint8, the same
    colours), so a following ``save`` to PLY carries the map. Without ``--out`` no
    figure is written (the step says so).
    """
    values = vertex_scalar_field(mesh, field, "render_map")
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise KernelError(f"render_map cannot write {suffix or 'a file without an extension'} ({path})",
                          hint=f"name the figure {Path(path).stem}.png, .pdf or .svg")
    unknown = [v for v in views if v not in VIEW_NAMES]
    if unknown or not views:
        raise KernelError(f"unknown view(s) {', '.join(map(repr, unknown)) or '(none given)'}",
                          hint=f"views are {', '.join(VIEW_NAMES)}")
    table = lookup_table(colormap)
    if table is None:
        raise KernelError(f"unknown colormap {colormap!r}", hint="e.g. viridis, turbo, jet, gray, magma, coolwarm")
    low, high = value_range(values, vmin, vmax)
    colors = np.empty((mesh.n_vertices, 4), dtype=np.uint8)
    colors[:, :3] = field_colors(values, table, low, high)
    colors[:, 3] = 255
    n_valid = int(np.isfinite(values).sum())
    stats = field_statistics(values, vertex_areas(mesh.vertices, mesh.faces), weighting=weighting)
    extend = extend_of(values, low, high)
    ctx.note(field=field, vmin=low, vmax=high, extend=extend, views=list(views),
             vertices_without_value=mesh.n_vertices - n_valid, median=stats["median"], weighting=weighting)
    target = ctx.output_file(path)
    if target is None:
        ctx.log(f"no --out folder: not writing {path}")
    else:
        normals = vertex_normals(mesh.vertices, mesh.faces)
        cameras = [view_camera(mesh.vertices, mesh.faces, values, view) for view in views]
        # One scale for all views, so they compare: the largest fills size_px.
        scale = min(pixels_per_unit(mesh.vertices, view_axes(*camera), size_px) for camera in cameras)
        rendered = [render_view(mesh.vertices, mesh.faces, values, normals, camera, size_px, table, low, high,
                                scale=scale) for camera in cameras]
        median = (f"{'area-weighted ' if weighting == 'area' else ''}median {stats['median']:.3g} {unit}"
                  if n_valid else "no value anywhere")
        missing = 100.0 * (mesh.n_vertices - n_valid) / max(mesh.n_vertices, 1)
        subtitle = f"{field} on {mesh.label}: {median}"
        labelled = len(views) > 1 or views[0] != "auto"
        figure = map_figure([image for image, _ in rendered], [scale for _, scale in rendered],
                            [(view if view != "auto" else "face-on") if labelled else "" for view in views],
                            table=table, low=low, high=high, extend=extend, field_label=f"{field} ({unit})",
                            title=title or ctx.specimen or mesh.label, subtitle=subtitle,
                            no_value=(f"no value ({missing:.1f} % of vertices)" if n_valid < mesh.n_vertices
                                      else ""), dpi=dpi)
        with atomic_write(target, "wb") as stream:
            figure.save(target, stream, dpi)
        ctx.note(figure=str(path))
    return mesh.with_fields(vertex={"color": colors}, step=f"render_map ({field})")
