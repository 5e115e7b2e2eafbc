"""``render_map``: a picture of a per-vertex field on the mesh, like Grabner et al. 2007 Fig. 11.

The triangles are z-buffered by the numpy rasterizer in :mod:`cartpipe.kernels._raster`
(300k faces in about a second); matplotlib only lays out the views, the colour bar
and the labels, and writes the PNG.
"""

from __future__ import annotations

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.meshio import atomic_write
from cartpipe.kernels._raster import NAMED_VIEWS, project, rasterize, view_axes
from cartpipe.kernels._geometry import vertex_normals
from cartpipe.kernels.thickness_stats import vertex_scalar_field

NO_VALUE_RGB = np.array([0.78, 0.78, 0.78])
BACKGROUND_RGB = np.array([1.0, 1.0, 1.0])
# Lambert shading keeps this much light on surfaces seen edge-on, so colours stay readable.
AMBIENT = 0.35
VIEW_NAMES = ("auto",) + tuple(NAMED_VIEWS)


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


def field_colors(values, cmap, norm) -> np.ndarray:
    """(n, 3) RGB in [0, 1] for a scalar field; NaN gets a neutral grey."""
    rgb = np.asarray(cmap(norm(np.where(np.isfinite(values), values, 0.0))))[..., :3]
    rgb[~np.isfinite(values)] = NO_VALUE_RGB
    return rgb


def render_view(vertices, faces, values, normals, view, size_px, cmap, norm) -> np.ndarray:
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
    cmap : matplotlib colormap
    norm : matplotlib.colors.Normalize

    Returns
    -------
    (h, w, 3) float ndarray
        Values in [0, 1]; white background.
    """
    if view == "auto":
        eye, up = auto_view(vertices, faces, values)
    elif isinstance(view, str):
        eye, up = NAMED_VIEWS[view]
    else:
        eye, up = view
    axes = view_axes(eye, up)
    xy, depth, shape = project(vertices, axes, size_px)
    raster = rasterize(xy, depth, faces, shape)
    covered = raster.face >= 0
    corner = faces[raster.face[covered]]                       # (k, 3) vertex ids
    weight = raster.barycentric[covered]                        # (k, 3)
    pixel_value = (values[corner] * weight).sum(axis=1)         # NaN if any corner has none
    pixel_normal = (normals[corner] * weight[..., None]).sum(axis=1)
    length = np.linalg.norm(pixel_normal, axis=1)
    facing = np.abs(pixel_normal @ axes[2]) / np.where(length > 0, length, 1.0)
    light = AMBIENT + (1 - AMBIENT) * facing
    image = np.empty(shape + (3,))
    image[...] = BACKGROUND_RGB
    image[covered] = field_colors(pixel_value, cmap, norm) * light[:, None]
    return image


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


def write_map_png(path, images, view_names, *, cmap, norm, field_label, title):
    """Lay out the views side by side with a colour bar and write the PNG atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.figure import Figure

    height = max(im.shape[0] for im in images)
    widths = [im.shape[1] for im in images]
    dpi = 100
    figure = Figure(figsize=((sum(widths) + 0.22 * height) / dpi, (height + 110) / dpi), dpi=dpi)
    FigureCanvasAgg(figure)
    grid = figure.add_gridspec(1, len(images) + 1, width_ratios=widths + [0.04 * height],
                               left=0.02, right=0.92, top=1 - 80 / (height + 110), bottom=0.03, wspace=0.05)
    for i, (image, name) in enumerate(zip(images, view_names)):
        ax = figure.add_subplot(grid[0, i])
        ax.imshow(image, interpolation="nearest")
        ax.set_title(name, fontsize=10)
        ax.set_axis_off()
    colorbar_axes = figure.add_subplot(grid[0, -1])
    figure.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=colorbar_axes, label=field_label)
    figure.suptitle(title, fontsize=11)
    with atomic_write(path, "wb") as stream:
        figure.savefig(stream, format="png", dpi=dpi, facecolor="white")


@kernel(
    "render_map",
    pops=[Input("mesh", description="mesh carrying the per-vertex field to show")],
    pushes=[Output("mesh", like="mesh", adds_fields=("color",),
                   description="the same mesh with vertex field `color` (RGBA uint8) for the saved PLY")],
    params=[
        Param("field", str, "thickness", description="per-vertex field to show"),
        Param("path", "path", "thickness_map.png", description="PNG to write, relative to --out", writes=True),
        Param("views", list, ["auto"], description=f"views side by side, each one of {', '.join(VIEW_NAMES)}"),
        Param("vmin", float, None, description="value at the low end of the colour bar (default 0, or the min)"),
        Param("vmax", float, None, description="value at the high end (default: the 99th percentile)"),
        Param("colormap", str, "viridis", description="matplotlib colormap name (viridis, turbo, jet, gray...)"),
        Param("unit", str, "mm", description="unit shown on the colour bar"),
        Param("size_px", int, 800, description="pixels along the longer side of each view", min=64, max=4000),
    ],
)
def render_map(ctx, mesh, *, field, path, views, vmin, vmax, colormap, unit, size_px):
    """Draw a colour map of a per-vertex field (thickness in mm) and colour the mesh with it.

    Writes a PNG with one shaded, orthographic view per entry of ``views`` and a
    colour bar with the field name and unit, like the thickness maps of Ateshian et
    al. (1991, Fig. 6) and Grabner et al. (2007, Fig. 11). Vertices without a value
    (NaN: rays that missed) are grey. Look at the picture before trusting the
    numbers: registration errors, inverted normals and rim artefacts show at once.

    Views: ``auto`` looks straight at the part of the surface that has values (along
    its mean normal); ``top``/``bottom`` look along -z/+z, ``front``/``back`` along
    +y/-y, ``left``/``right`` along +x/-x of the mesh coordinates. The colour range
    defaults to 0 (or the minimum, if negative) .. 99th percentile, so a few rim
    outliers do not wash out the map; fix ``vmin``/``vmax`` to compare specimens.

    The mesh is pushed back with the vertex field ``color`` (RGBA, uint8, the same
    colours), so a following ``save`` to PLY carries the map. Without ``--out`` no
    PNG is written (the step says so). Rendering is a vectorized z-buffer: 300k
    faces take about a second per view.
    """
    values = vertex_scalar_field(mesh, field, "render_map")
    unknown = [v for v in views if v not in VIEW_NAMES]
    if unknown or not views:
        raise KernelError(f"unknown view(s) {', '.join(map(repr, unknown)) or '(none given)'}",
                          hint=f"views are {', '.join(VIEW_NAMES)}")
    # matplotlib is imported here, not at module level: every cartpipe command imports
    # all kernel modules, and only this kernel needs it.
    from matplotlib import colormaps
    from matplotlib.colors import Normalize

    if colormap not in colormaps:
        raise KernelError(f"unknown colormap {colormap!r}", hint="e.g. viridis, turbo, jet, gray, magma")
    cmap = colormaps[colormap]
    low, high = value_range(values, vmin, vmax)
    norm = Normalize(vmin=low, vmax=high, clip=True)
    colors = np.empty((mesh.n_vertices, 4), dtype=np.uint8)
    colors[:, :3] = np.round(field_colors(values, cmap, norm) * 255).astype(np.uint8)
    colors[:, 3] = 255
    n_valid = int(np.isfinite(values).sum())
    ctx.note(field=field, vmin=low, vmax=high, views=list(views), vertices_without_value=mesh.n_vertices - n_valid)
    target = ctx.output_file(path)
    if target is None:
        ctx.log(f"no --out folder: not writing {path}")
    else:
        normals = vertex_normals(mesh.vertices, mesh.faces)
        images = [render_view(mesh.vertices, mesh.faces, values, normals, view, size_px, cmap, norm)
                  for view in views]
        median = f"median {np.nanmedian(values):.3g} {unit}, " if n_valid else ""
        title = (f"{mesh.label}: {field} ({median}"
                 f"{100.0 * (mesh.n_vertices - n_valid) / max(mesh.n_vertices, 1):.1f} % of vertices without value)")
        write_map_png(target, images, list(views), cmap=cmap, norm=norm, field_label=f"{field} ({unit})",
                      title=title)
        ctx.note(png=str(path))
    return mesh.with_fields(vertex={"color": colors}, step=f"render_map ({field})")
