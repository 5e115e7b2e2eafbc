"""``area``: total surface area of a mesh (Grabner et al. 2007, Section 3.7).

Method: docs/methods/volume-area.md.
"""

from __future__ import annotations

from cartpipe import Input, Output, kernel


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
    return mesh.area
