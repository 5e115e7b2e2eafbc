"""Shewchuk's Triangle on a planar straight-line graph, through whichever binding is installed.

Two Python bindings wrap the same Triangle 1.6 C library: ``triangle`` (preferred: it passes
numpy arrays straight through) and MeshPy's ``meshpy.triangle`` (wheels for Linux aarch64
and CPython 3.14, where ``triangle`` has none; it copies points one by one, about 4x slower
on 100k points). Given the same switches both return the same points and triangles, bit
for bit (``tests/geometry/test_triangulate.py``). pyproject.toml installs exactly one of them per
platform.
"""

from __future__ import annotations

import numpy as np

INSTALL_HINT = "pip install triangle (CPython <= 3.13 on x86_64 and macOS arm64) or pip install meshpy (anywhere)"


def triangulate(vertices, segments, switches: str, holes=None, binding=None):
    """Triangulate a planar straight-line graph with Triangle.

    Parameters
    ----------
    vertices : (n, 2) float array_like
        Input points; they are the first ``n`` points of the result.
    segments : (m, 2) int array_like
        Edges that the triangulation must contain (indices into ``vertices``).
    switches : str
        Triangle's command-line switches, e.g. ``"pQ"`` or ``"pYQq30a0.1"``; zero-based
        indexing (``z``) is always added.
    holes : (h, 2) float array_like, optional
        A point inside each hole.
    binding : {None, "triangle", "meshpy"}
        Which binding to use; default the first one installed, in that order.

    Returns
    -------
    points : (k, 2) float64 ndarray
        The input vertices followed by the Steiner points Triangle added.
    triangles : (t, 3) int64 ndarray
        Counter-clockwise triangles, indices into ``points``.

    Raises
    ------
    ImportError
        Neither binding is installed.

    Examples
    --------
    >>> square = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
    >>> points, triangles = triangulate(square, [[0, 1], [1, 2], [2, 3], [3, 0]], "pQ")
    >>> points.shape, triangles.shape
    ((4, 2), (2, 3))
    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 2)
    segments = np.ascontiguousarray(segments, dtype=np.int32).reshape(-1, 2)
    holes = None if holes is None or len(holes) == 0 else np.ascontiguousarray(holes, np.float64).reshape(-1, 2)
    if binding is None:
        binding = available_binding()
    run = {"triangle": _with_triangle, "meshpy": _with_meshpy}[binding]
    points, triangles = run(vertices, segments, switches, holes)
    return np.asarray(points, dtype=np.float64).reshape(-1, 2), np.asarray(triangles, dtype=np.int64).reshape(-1, 3)


def available_binding() -> str:
    """The first Triangle binding that imports.

    Returns
    -------
    {"triangle", "meshpy"}

    Raises
    ------
    ImportError
        Neither is installed (the message says how to install one).

    Examples
    --------
    >>> available_binding() in ("triangle", "meshpy")
    True
    """
    for name, module in (("triangle", "triangle"), ("meshpy", "meshpy.triangle")):
        try:
            __import__(module)
        except ImportError:
            continue
        return name
    raise ImportError(f"cartpipe needs a binding of Shewchuk's Triangle: {INSTALL_HINT}")


def _with_triangle(vertices, segments, switches, holes):
    import triangle

    pslg = {"vertices": vertices}
    if len(segments):
        pslg["segments"] = segments
    if holes is not None:
        pslg["holes"] = holes
    result = triangle.triangulate(pslg, switches)  # the binding adds "z" itself
    return result["vertices"], result.get("triangles", np.empty((0, 3)))


def _with_meshpy(vertices, segments, switches, holes):
    from meshpy import triangle as meshpy_triangle

    info = meshpy_triangle.MeshInfo()
    info.set_points(vertices)
    if len(segments):
        info.set_facets(segments)
    if holes is not None:
        info.set_holes(holes)
    out = meshpy_triangle.MeshInfo()
    meshpy_triangle.internals.triangulate("z" + switches, info, out, meshpy_triangle.MeshInfo(), None)
    return np.array(out.points), np.array(out.elements).reshape(-1, 3)
