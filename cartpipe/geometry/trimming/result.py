"""What correspondence trimming reads and returns: per-vertex facts, the result, the vanishing error."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Why a face was removed, in :attr:`TrimResult.removed_by`.
KEPT, EXTENT, THICK, PINCH, WALL = 0, 1, 2, 3, 4
#: Report names of the criteria.
CRITERIA = {EXTENT: "extent", THICK: "d0", WALL: "wall", PINCH: "pinch"}


@dataclass
class Correspondence:
    """Per-vertex facts about the other surface, as written by the ``distance`` kernel.

    Attributes
    ----------
    distance : (n,) float ndarray
        Distance of each vertex to the other surface (mm).
    closest_face : (n,) int ndarray
        Face of the other surface holding the closest point.
    closest_point : (n, 3) float ndarray
        The closest point itself.

    Examples
    --------
    >>> facts = Correspondence(np.zeros(2), np.zeros(2, int), np.zeros((2, 3)))
    >>> facts.copy().distance.tolist()
    [0.0, 0.0]
    """

    distance: np.ndarray
    closest_face: np.ndarray
    closest_point: np.ndarray

    def copy(self) -> "Correspondence":
        """A copy with its own (writable) float64 / int64 arrays."""
        return Correspondence(np.array(self.distance, dtype=np.float64), np.array(self.closest_face, dtype=np.int64),
                              np.array(self.closest_point, dtype=np.float64))


@dataclass
class TrimResult:
    """What :func:`~cartpipe.geometry.trimming.trim_correspondence` keeps and removes, for surfaces 1 and 2.

    Attributes
    ----------
    removed_by : tuple of two (m_i,) int8 ndarrays
        Per face: ``KEPT``, or the criterion that removed it: ``EXTENT`` (a, hanging
        over the other border), ``THICK`` (b, border thicker than d0), ``WALL`` (c, a
        steep flap diverging from the other surface at the border) or ``PINCH``
        (hanging on by one border vertex at the end).
    footprint : tuple of two (m_i,) float ndarrays
        Per face: its area projected onto the other surface (area times the mean
        ``|cos|`` to the other surface's normals at its corners' closest points, as they
        were when it was removed or at the end), for the share of the joint a criterion
        took: a tall tissue wall covers little of it.
    correspondence : tuple of two Correspondence
        Facts about the other *trimmed* surface, for every vertex (indices still refer
        to the untrimmed other surface; meaningful on kept vertices).
    passes : int
        Passes of criteria (b) and (c) over both surfaces, the last one removing nothing.
    recomputed : tuple of two ints
        Vertices whose facts were recomputed because their closest face was removed.
    closest_on_border : tuple of two (n_i,) bool ndarrays
        Whether each vertex's closest point lies on the border of the other trimmed surface.
    """

    removed_by: tuple
    footprint: tuple
    correspondence: tuple
    passes: int
    recomputed: tuple
    closest_on_border: tuple

    @property
    def keep(self) -> tuple:
        """Faces kept on each surface, (m_i,) bool ndarrays."""
        return tuple(r == KEPT for r in self.removed_by)

    def trimmed_share(self, criteria=(THICK, WALL)) -> tuple:
        """Percent of each surface's footprint (after criterion (a)) that ``criteria`` removed."""
        shares = []
        for removed_by, footprint in zip(self.removed_by, self.footprint):
            total = footprint[removed_by != EXTENT].sum()
            taken = footprint[np.isin(removed_by, criteria)].sum()
            shares.append(float(100.0 * taken / total) if total > 0 else 0.0)
        return tuple(shares)

    def removed(self, criterion) -> tuple:
        """Faces removed from each surface by ``criterion`` (``EXTENT``, ``THICK``, ``WALL`` or ``PINCH``)."""
        return tuple(int(np.count_nonzero(r == criterion)) for r in self.removed_by)


_VANISHED = {
    EXTENT: ("trimming removed all of {name}: its faces all hang over the border of the other "
             "surface, so the two surfaces do not overlap"),
    THICK: ("d0 = {d0:g} mm is too small for this specimen: shrinking {name} until its border "
            "is within d0 of the other surface removed all of it"),
    WALL: ("trimming removed all of {name}: it stands at more than {angle:g} degrees to the other "
           "surface, so the two surfaces do not face each other"),
}


class SurfacesVanished(ValueError):
    """Trimming removed every face of surface ``index`` (0 or 1) by ``criterion`` (EXTENT, THICK or WALL).

    Examples
    --------
    >>> SurfacesVanished(THICK, 0, 2.0, 45.0).message_for("'cartilage'")[:35]
    'd0 = 2 mm is too small for this spe'
    """

    def __init__(self, criterion, index, d0, angle):
        self.criterion, self.index, self.d0, self.angle = criterion, index, d0, angle
        super().__init__(self.message_for(f"surface {index + 1}"))

    def message_for(self, name):
        """The message, with the surface called ``name``."""
        return _VANISHED[self.criterion].format(name=name, d0=self.d0, angle=self.angle)
