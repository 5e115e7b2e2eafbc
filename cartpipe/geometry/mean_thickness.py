"""Mean thickness of a layer from its volume and its two surface areas, ``2 V / (A1 + A2)``.

Method: docs/methods/volume-area.md
"""

from __future__ import annotations

import math


def mean_thickness_2v(volume: float, area_1: float, area_2: float) -> float:
    """Average thickness ``d = 2 V / (A1 + A2)`` of a thin layer.

    Method: docs/methods/volume-area.md#mean-thickness

    Parameters
    ----------
    volume : float
        Volume of the closed surface (mm^3).
    area_1, area_2 : float
        Areas of the two surfaces before they were stitched together (mm^2).

    Returns
    -------
    float
        In mm.

    Examples
    --------
    A 2 mm slab over 10 mm x 10 mm:

    >>> mean_thickness_2v(200.0, 100.0, 100.0)
    2.0
    """
    total = area_1 + area_2
    if not (total > 0 and math.isfinite(total)):
        raise ValueError(f"the two areas must be positive, got {area_1:g} and {area_2:g} mm^2")
    return 2.0 * volume / total


