"""``volume``: enclosed volume of a closed surface (Grabner et al. 2007, Section 3.7)."""

from __future__ import annotations

import numpy as np

from cartpipe import Input, KernelError, Output, kernel
from cartpipe.kernels._topology import edge_report


def enclosed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume of a closed triangle mesh, summed over tetrahedra to the mesh centre.

    The apex is the centre of the bounding box (Grabner 3.7) so the sum does not
    lose digits to a far-away origin.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        Closed, consistently oriented; outward normals give a positive volume.

    Returns
    -------
    float

    Examples
    --------
    >>> v = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> round(enclosed_volume(v, f), 12)
    0.166666666667
    """
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    a, b, c = (vertices[faces[:, i]] - centre for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


@kernel(
    "volume",
    pops=[Input("mesh", keep=True, description="closed surface (left on the stack)")],
    pushes=[Output("volume", unit="mm^3", description="enclosed volume")],
)
def volume(ctx, mesh):
    """Volume enclosed by a closed, consistently oriented surface.

    Sums the signed tetrahedra from every triangle to the mesh centre (Grabner 3.7).
    An open or non-manifold mesh is refused: its "volume" would depend on where
    the centre is. A closed mesh whose normals point inwards gives a negative sum;
    its absolute value is reported with a warning.
    """
    report = edge_report(mesh.faces)
    if not report.is_closed_oriented_manifold:
        raise KernelError(
            f"mesh {mesh.label!r} is not a closed, consistently oriented surface: {report.problems()}",
            hint="stitch the cartilage and bone surfaces first (pipelines/volume.yaml), "
                 "or fill holes / repair the mesh",
        )
    signed = enclosed_volume(mesh.vertices, mesh.faces)
    if signed < 0:
        ctx.warn(f"mesh {mesh.label!r} has inward-facing normals; reporting |volume|")
    return abs(signed)
