"""Pictures of a per-vertex field on a mesh, without matplotlib.

:mod:`~cartpipe.geometry.raster.zbuffer` rasterizes orthographic views of the triangles,
:mod:`~cartpipe.geometry.raster.field_map` shades and colours them by a field (with the
tables of :mod:`~cartpipe.geometry.raster.colormaps`), :mod:`~cartpipe.geometry.raster.map_figure`
lays the views out with scale and colour bars, and :mod:`~cartpipe.geometry.raster.figure`
writes the page as PNG, PDF or SVG. Method: docs/methods/render-map.md
"""
