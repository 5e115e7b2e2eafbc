"""Clip triangles by half-planes of linear functions: areas and integrals of sub-triangle regions.

The contact kernel decides membership with functions known at the vertices and
interpolated linearly over each triangle (the signed gap, the margin to the opposite
surface's border). Where such a function changes sign inside a triangle, the region it
bounds is a convex polygon, the triangle cut along the function's iso-line. Clipping
(Sutherland & Hodgman 1974) with every function in turn gives that polygon exactly, so
areas converge with the square of the mesh spacing instead of jumping by whole triangles.

Polygons are padded arrays ``(k, max_corners, d)`` with a corner count per polygon, so
every step is vectorized over the polygons; the only Python loop runs over corner
positions (at most ``3 + number of clips``).

Examples
--------
The unit right triangle cut along ``x = 0.5`` keeps a trapezoid of area 3/8:

>>> corners = np.array([[[0., 0, 0], [1, 0, 0], [0, 1, 0]]])
>>> polygons = ConvexPolygons.from_triangles(corners)
>>> kept = polygons.clip(0.5 - polygons.feature(0))
>>> kept.areas().tolist()
[0.375]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ConvexPolygons:
    """Convex planar polygons whose corners carry features that vary linearly over them.

    Attributes
    ----------
    corners : (k, c, d) float ndarray
        Features of every corner: the first three are the 3D position, the rest are any
        linear functions (interpolated along edges when a clip creates a corner). Rows past
        ``count`` are padding.
    count : (k,) int ndarray
        Number of corners of each polygon (0 for an empty polygon, else >= 3).
    """

    corners: np.ndarray
    count: np.ndarray

    @classmethod
    def from_triangles(cls, positions, features=None) -> "ConvexPolygons":
        """Triangles as polygons.

        Parameters
        ----------
        positions : (k, 3, 3) float ndarray
            The three corner positions of each triangle.
        features : (k, 3, f) float ndarray, optional
            Values of ``f`` linear functions at the corners.
        """
        positions = np.asarray(positions, dtype=np.float64)
        corners = positions if features is None else np.concatenate([positions, features], axis=2)
        return cls(corners, np.full(len(corners), 3, dtype=np.int64))

    def feature(self, index: int) -> np.ndarray:
        """(k, c) values of feature ``index`` at the corners (0-2 are x, y, z)."""
        return self.corners[:, :, index]

    def clip(self, values) -> "ConvexPolygons":
        """Keep the part of every polygon where a linear function is >= 0.

        Parameters
        ----------
        values : (k, c) float ndarray
            The function at every corner (padding entries are ignored), e.g. a feature
            minus a threshold.

        Returns
        -------
        ConvexPolygons
            At most one corner more than before (a convex polygon cut by a line).
        """
        k, width, _ = self.corners.shape
        if width == 0:  # every polygon already clipped away: nothing left to cut
            return self
        positions = np.arange(width)
        valid = positions[None, :] < self.count[:, None]
        following = np.where(positions[None, :] + 1 < self.count[:, None], positions[None, :] + 1, 0)
        rows = np.arange(k)[:, None]
        here, there = values, values[rows, following]
        inside_here = here >= 0
        crossing = valid & (inside_here != (there >= 0))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(crossing, here / (here - there), 0.0)
        start, end = self.corners, self.corners[rows, following]
        cut = start + t[:, :, None] * (end - start)
        # Each edge emits its start corner if inside, then its crossing point if any.
        emitted = np.stack([start, cut], axis=2).reshape(k, 2 * width, -1)
        keep = np.stack([valid & inside_here, crossing], axis=2).reshape(k, 2 * width)
        count = keep.sum(axis=1)
        new_width = int(count.max()) if k else 0
        order = np.argsort(~keep, axis=1, kind="stable")[:, :new_width]
        corners = np.take_along_axis(emitted, order[:, :, None], axis=1)
        return ConvexPolygons(corners, np.where(count >= 3, count, 0))

    def _fan(self):
        """Fan triangles (corner 0, i, i + 1): vector areas (k, c-2, 3) and which of them exist."""
        p = self.corners[:, :, :3]
        first = p[:, :1]
        vector_area = 0.5 * np.cross(p[:, 1:-1] - first, p[:, 2:] - first)
        exists = np.arange(1, p.shape[1] - 1)[None, :] < (self.count[:, None] - 1)
        return vector_area * exists[:, :, None], exists

    def areas(self) -> np.ndarray:
        """(k,) area of every polygon (the fan of a convex planar polygon never overlaps itself)."""
        if self.corners.shape[1] < 3:
            return np.zeros(len(self.corners))
        vector_area, _ = self._fan()
        return np.linalg.norm(vector_area.sum(axis=1), axis=1)

    def integrals(self, index: int) -> np.ndarray:
        """(k,) integral of feature ``index`` over every polygon (exact for a linear feature).

        A linear function integrates over a triangle to its area times the mean of its
        corner values; the fan triangles of a convex polygon tile it.
        """
        if self.corners.shape[1] < 3:
            return np.zeros(len(self.corners))
        vector_area, _ = self._fan()
        area = np.linalg.norm(vector_area, axis=2)
        f = self.corners[:, :, index]
        mean = (f[:, :1] + f[:, 1:-1] + f[:, 2:]) / 3.0
        return np.sum(area * mean, axis=1)

    def max_feature(self, index: int) -> np.ndarray:
        """(k,) largest value of feature ``index`` on every polygon (at a corner); -inf when empty."""
        valid = np.arange(self.corners.shape[1])[None, :] < self.count[:, None]
        return np.max(np.where(valid, self.corners[:, :, index], -np.inf), axis=1, initial=-np.inf)
