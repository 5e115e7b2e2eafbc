"""Contact area between two opposing cartilage surfaces (Grabner et al. 2007, Section 3.8, Fig. 9).

Two relaxed cartilage surfaces moved into their loaded relative position overlap; by the
Winkler elastic foundation model the overlapping area approximates the contact area under
load. A point p of surface A gets a signed gap to surface B (:func:`signed_gap`): the
distance to its closest point q on B, positive when q lies ahead of p along A's outward
normal, negative when behind (an overlap). p is in contact when

1. ``-eps2 < gap < eps1`` (Fig. 9 step 1: eps1 allows for the surface uncertainty, eps2 for
   the deformation),
2. with the side read off A's normal (step 2), and
3. q is not on B's border (step 3: there A extends past B; B's border includes its holes).

``method="clip"`` (:func:`contact_region`) goes beyond the paper's per-triangle decision:
every triangle of A is cut along the iso-lines ``gap = eps1``, ``gap = -eps2`` of the
linearly interpolated gap and along B's border (where a signed margin to the border,
measured along B, crosses zero, :func:`across_border`), with the convex clipping of
:mod:`cartpipe.geometry.contact.clip`, so the area converges with the square of the mesh
spacing. ``method="triangle"`` counts a triangle whole when its gap range meets
``(-eps2, eps1)`` and not all its corners are past B's border (the paper).

Closed solids (MRI/CT segmentations) take part with their side facing the other surface
(:func:`cartpipe.geometry.facing.facing_faces`, :func:`facing_masks`).

References
----------
Grabner G. et al. (2007). Section 3.8, Fig. 9 and Table 3.
"""

from cartpipe.geometry.contact.clip import ConvexPolygons
from cartpipe.geometry.contact.measure import DEFAULT_EPS1_MM, DEFAULT_EPS2_MM, ContactResult, measure_contact
from cartpipe.geometry.contact.region import METHODS, ContactRegion, contact_region, corners_flagged
from cartpipe.geometry.contact.sides import FacingSide, contact_against, facing_side, outward_faces
from cartpipe.geometry.contact.surface import OpposingSurface, SignedGap, across_border, signed_gap

__all__ = ["ConvexPolygons", "DEFAULT_EPS1_MM", "DEFAULT_EPS2_MM", "ContactResult", "measure_contact", "METHODS",
           "ContactRegion", "contact_region", "corners_flagged", "FacingSide", "contact_against", "facing_side",
           "outward_faces", "OpposingSurface", "SignedGap", "across_border", "signed_gap"]
