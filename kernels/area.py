"""``area``: total surface area of a mesh (Grabner et al. 2007, Section 3.7)."""

from __future__ import annotations

import numpy as np

from cartpipe import Input, Output, kernel


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area of every triangle.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray

    Returns
    -------
    (m,) float ndarray
        Areas in the squared unit of ``vertices``.

    Examples
    --------
    >>> triangle_areas(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))
    array([0.5])
    """
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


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
