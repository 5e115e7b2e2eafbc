"""Correspondence trimming of two facing surfaces (Grabner et al. 2007, 3.5): :func:`trim_correspondence`.

Method: docs/methods/trimming.md
"""

from cartpipe.geometry.trimming.result import (CRITERIA, EXTENT, KEPT, PINCH, THICK, WALL, Correspondence,
                                               SurfacesVanished, TrimResult)
from cartpipe.geometry.trimming.trim import NORMAL_RADIUS_MM, WALL_ANGLE_DEG, trim_correspondence
from cartpipe.geometry.trimming.reindex import reindexed_correspondence
