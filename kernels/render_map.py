"""``render_map``: a figure of a per-vertex field on the mesh, like Grabner et al. 2007 Fig. 11.

Method: docs/methods/render-map.md; the views are drawn by :mod:`cartpipe.geometry.raster`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.raster.colormaps import lookup_table
from cartpipe.geometry.raster.field_map import VIEW_NAMES, extend_of, field_colors, render_views, value_range
from cartpipe.geometry.raster.figure import FORMATS
from cartpipe.geometry.raster.map_figure import map_figure
from cartpipe.geometry.vertex_geometry import vertex_areas
from cartpipe.kernels._support import vertex_scalar_field
from cartpipe.meshio import atomic_write
from cartpipe.stats.field_statistics import field_statistics


@kernel(
    "render_map",
    pops=[Input("mesh", description="mesh carrying the per-vertex field to show")],
    pushes=[Output("mesh", like="mesh", adds_fields=("color",),
                   description="the same mesh with vertex field `color` (RGBA uint8) for the saved PLY")],
    params=[
        Param("field", str, "thickness", description="per-vertex field to show"),
        Param("path", "path", "thickness_map.png",
              description="figure to write, relative to --out: .png, or .pdf / .svg for a vector figure",
              writes=True, suffixes=tuple(FORMATS)),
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

    Writes a figure (``.png``, ``.pdf`` or ``.svg`` by the file name) with one shaded view
    per entry of ``views``, at one scale, with a scale bar, a colour bar and the specimen
    and median in the title; vertices without a value are grey. The mesh is pushed back
    with the vertex field ``color`` (RGBA uint8), so a following ``save`` to PLY carries the
    map. Without ``--out`` no figure is written. Method: docs/methods/render-map.md.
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
    if vmin is not None and vmax is not None and not vmax > vmin:
        raise KernelError(f"render_map: vmax ({vmax:g}) must be above vmin ({vmin:g})",
                          hint="give the colour bar's low end as vmin and its high end as vmax")
    low, high = value_range(values, vmin, vmax)
    default_low, default_high = value_range(values, None, None)
    if (vmin is not None and vmax is None and default_high <= vmin) or \
            (vmax is not None and vmin is None and default_low >= vmax):
        ctx.warn(f"render_map: the colour bar runs {low:g} to {high:g}: the bound given lies beyond the field's "
                 f"other end by default ({default_low:g} to {default_high:g}), so that end was moved; give both")
    colors = np.empty((mesh.n_vertices, 4), dtype=np.uint8)
    colors[:, :3] = field_colors(values, table, low, high)
    colors[:, 3] = 255
    n_valid = int(np.isfinite(values).sum())
    stats = field_statistics(values, vertex_areas(mesh.vertices, mesh.faces, mesh.face_areas), weighting=weighting)
    extend = extend_of(values, low, high)
    ctx.note(field=field, vmin=low, vmax=high, extend=extend, views=list(views),
             vertices_without_value=mesh.n_vertices - n_valid, median=stats["median"], weighting=weighting)
    target = ctx.output_file(path)
    if target is None:
        ctx.log(f"no --out folder: not writing {path}")
        return mesh.with_fields(vertex={"color": colors}, step=f"render_map ({field})")
    images, scale = render_views(mesh.vertices, mesh.faces, values, views, size_px, table, low, high,
                                 face_normals=mesh.face_normal_vectors)
    median = (f"{'area-weighted ' if weighting == 'area' else ''}median {stats['median']:.3g} {unit}"
              if n_valid else "no value anywhere")
    missing = 100.0 * (mesh.n_vertices - n_valid) / max(mesh.n_vertices, 1)
    labelled = len(views) > 1 or views[0] != "auto"
    figure = map_figure(images, [scale] * len(images),
                        [(view if view != "auto" else "face-on") if labelled else "" for view in views],
                        table=table, low=low, high=high, extend=extend, field_label=f"{field} ({unit})",
                        title=title or ctx.specimen or mesh.label, subtitle=f"{field} on {mesh.label}: {median}",
                        no_value=f"no value ({missing:.1f} % of vertices)" if n_valid < mesh.n_vertices else "",
                        dpi=dpi)
    with atomic_write(target, "wb") as stream:
        figure.save(target, stream, dpi)
    ctx.note(figure=str(path))
    return mesh.with_fields(vertex={"color": colors}, step=f"render_map ({field})")
