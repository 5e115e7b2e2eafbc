"""Cartilage thickness maps: along the bone normal from the bone (Ateshian et al. 1991), or to the nearest point.

:func:`open_surface_thickness` measures between two open surfaces (a scanned articular
surface over its bone), :func:`closed_solid_thickness` the length of the bone normal inside
a closed cartilage solid (a segmentation; the rule is :mod:`cartpipe.geometry.solid_thickness`),
:func:`nearest_thickness` the distance to the nearest point of the other surface.
"""

from cartpipe.geometry.thickness.checks import refuse_identical, repeated_directed_edges, shared_vertices
from cartpipe.geometry.thickness.closed_solid import ClosedSolidThickness, closed_solid_thickness
from cartpipe.geometry.thickness.nearest import nearest_thickness
from cartpipe.geometry.thickness.open_surface import OpenSurfaceThickness, open_surface_thickness
from cartpipe.geometry.thickness.rays import RayThickness, inverted_components, normal_ray_thickness

__all__ = ["ClosedSolidThickness", "OpenSurfaceThickness", "RayThickness", "closed_solid_thickness",
           "inverted_components", "nearest_thickness", "normal_ray_thickness", "open_surface_thickness",
           "refuse_identical", "repeated_directed_edges", "shared_vertices"]
