"""Hole filling with surface-fitted quality patches (Grabner et al. 2007, 3.2; Wang & Oliveira 2003)."""

from cartpipe.geometry.hole_filling.fill import HoleFillResult, fill_holes
from cartpipe.geometry.hole_filling.patches import FAIRING_CIRCLE, FAIRING_DEVELOPED, PLANE_FIT

__all__ = ["fill_holes", "HoleFillResult", "PLANE_FIT", "FAIRING_DEVELOPED", "FAIRING_CIRCLE"]
