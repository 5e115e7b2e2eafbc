"""Hole filling with surface-fitted quality patches (Grabner et al. 2007, 3.2; Wang & Oliveira 2003).

Method: docs/methods/hole-filling.md

References
----------
Wang, J., Oliveira, M. M. (2003). A hole-filling strategy for reconstruction of smooth surfaces
in range images. SIBGRAPI, 11-18.
Liepa, P. (2003). Filling holes in meshes. Eurographics Symposium on Geometry Processing, 200-205.
Shewchuk, J. R. (1996). Triangle: engineering a 2D quality mesh generator and Delaunay triangulator.
Grabner, M., et al. (2007). Measurement of human cartilage geometry, Section 3.2
(/work/shared/papers/grabner-2007-measurement-of-human-cartilage-geometry.txt).
"""

from cartpipe.geometry.hole_filling.fill import HoleFillResult, fill_holes
from cartpipe.geometry.hole_filling.patches import FAIRING_CIRCLE, FAIRING_DEVELOPED, PLANE_FIT

__all__ = ["fill_holes", "HoleFillResult", "PLANE_FIT", "FAIRING_DEVELOPED", "FAIRING_CIRCLE"]
