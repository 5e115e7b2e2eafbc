"""``area``: total surface area of a mesh (Grabner et al. 2007, Section 3.7)."""

from __future__ import annotations


from cartpipe import Input, Output, kernel
from cartpipe.geometry.areas import triangle_areas








@kernel(
    "area",
    pops=[Input("mesh", keep=True, description="surface to measure (left on the stack)")],
    pushes=[Output("area", unit="mm^2", description="sum of the triangle areas")],
)
def area(ctx, mesh):
    """Total surface area: the sum of the areas of all triangles.

    Works on open and closed meshes. Use ``as:`` to name the result
    (``- area: {as: cartilage_area}``).
    """
    return float(triangle_areas(mesh.vertices, mesh.faces).sum())
