"""Thickness of a closed cartilage solid along the bone normals, from the bone (Ateshian et al. 1991).

A segmentation (MRI, CT) gives the cartilage as a closed solid sitting on a bone mesh.
Ateshian's thickness at a point of the subchondral bone is the length of the segment
along the bone normal that lies inside the cartilage. Each bone vertex casts one ray
along its normal (at a declared scale, :func:`cartpipe.geometry.normals.vertex_normals_at_scale`)
and the crossings of that ray with the solid decide what the vertex gets.

The rule
--------
With ``n`` the face normal pointing out of the solid, a crossing *enters* the solid
when ``n . d < 0`` (``d`` the ray direction) and *leaves* it otherwise.

1. **Footprint.** A bone vertex is under the cartilage footprint when its ray, searched
   from the vertex, either first leaves the solid (the vertex lies on or inside the
   solid: the bone meets or slightly penetrates the cartilage) or first enters it within
   ``max_gap`` (a segmentation a voxel off the bone). Every other vertex (nothing ahead,
   or the solid entered farther away, e.g. through its side wall from beyond the rim, a
   bone vertex that sticks out through the articular surface, or one lying on the
   articular surface itself, within Embree's 1 micrometre, where the cartilage has
   ended) is ``OUTSIDE_FOOTPRINT``: NaN, and not a ray of the map at all.
2. **Sample.** For a footprint vertex the thickness is the distance from the entry (the
   vertex itself when it is inside) to the next crossing, where the ray leaves the solid,
   so a gap between bone and solid is never counted as cartilage.
3. **Not a sample (NaN, never 0, never a chord).** A footprint ray is a *miss* when
     - ``SIDE_WALL``: it leaves through a face whose normal (at scale) is inclined more
       than ``wall_angle_deg`` to the ray: the side wall at the rim, where the segment is
       a chord of the rim, not a thickness;
     - ``NO_EXIT``: it does not leave the solid within ``max_distance``;
     - ``CROSSES_BONE``: it crosses the bone again before leaving the solid (a curved,
       thin rim), so the segment is not inside the cartilage;
     - ``ENTERS_TWICE``: after entering it enters again before leaving (a self-intersecting
       or partly inverted solid);
     - ``GRAZING``: it leaves through a face within ``GRAZING_DEG`` of parallel to it, or
       right where it entered (a ray running along the solid's surface at the rim): where
       it leaves is not defined.
   Vertices without a normal (only degenerate faces around them) are ``NO_NORMAL``.

Rays are traced with Embree (:class:`cartpipe.geometry.raycast.RayCaster`); a second ray
starts ``RESTART_MM`` past the entry to find the exit, so a solid thinner than that
(2 micrometres) reads as ``NO_EXIT``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.areas import triangle_normals
from cartpipe.geometry.raycast import ORIGIN_BACKOFF_MM, RayCaster

SAMPLE, OUTSIDE_FOOTPRINT, SIDE_WALL, NO_EXIT, CROSSES_BONE, ENTERS_TWICE, GRAZING, NO_NORMAL = range(8)
#: Names of the categories, indexed by their code.
CATEGORY_NAMES = ("sample", "outside_footprint", "side_wall", "no_exit", "crosses_bone", "enters_twice",
                  "grazing", "no_normal")
#: One line per category, for reports.
CATEGORY_MEANINGS = {
    "sample": "the ray's length inside the solid, from the bone (or the gap's far side) to the articular surface",
    "outside_footprint": "not under the cartilage: the ray neither starts in the solid nor enters it within "
                         "max_gap (beyond the rim, or the bone sticks out through the articular surface); no ray",
    "side_wall": "leaves through a face steeper than wall_angle_deg to it: a chord of the rim, NaN",
    "no_exit": "does not leave the solid within max_mm (or runs out along its wall at the rim), NaN",
    "crosses_bone": "crosses the bone again before leaving the solid (thin curved rim), NaN",
    "enters_twice": "enters the solid twice in a row (self-intersecting or partly inverted solid), NaN",
    "grazing": "leaves through a face nearly parallel to it, or where it entered: exit undefined, NaN",
    "no_normal": "only degenerate faces around the vertex: no direction, no ray",
}
#: A crossing whose face is within this angle of parallel to the ray is numerically undefined.
GRAZING_DEG = 5.0
#: The exit is searched from this far past the entry (twice Embree's origin back-off, so the
#: entry face itself is never found again).
RESTART_MM = 2.0 * ORIGIN_BACKOFF_MM
#: A bone crossing closer than this to the ray's origin is the bone around the vertex itself.
BONE_CLEARANCE_MM = 0.01


@dataclass(frozen=True)
class SolidThickness:
    """Result of :func:`solid_thickness_along_normals`.

    Attributes
    ----------
    thickness : (n,) float ndarray
        Length of the ray inside the solid; NaN unless ``category == SAMPLE``.
    category : (n,) int8 ndarray
        One of the codes of :data:`CATEGORY_NAMES`.
    entry : (n,) float ndarray
        Distance from the vertex to where the ray enters the solid (0 for a vertex inside
        it, NaN outside the footprint).
    depth_inside : (n,) float ndarray
        For a vertex inside the solid, how far behind it the ray entered the solid (how
        deep the bone penetrates the cartilage there); NaN otherwise or beyond ``max_distance``.
    first_face : (n,) int ndarray
        The solid face the ray meets first (the exit for a vertex inside the solid, the entry
        otherwise) for the vertices under the footprint; -1 elsewhere. It tells which part of a
        solid made of several (two compartments segmented apart) a ray measures.
    exits_beyond : (n,) bool ndarray
        The ``NO_EXIT`` rays that do leave the solid, beyond ``max_distance``: the solid is
        thicker than that there (the other ``NO_EXIT`` rays run out along its wall at the rim).
    """

    thickness: np.ndarray
    category: np.ndarray
    entry: np.ndarray
    depth_inside: np.ndarray
    first_face: np.ndarray
    exits_beyond: np.ndarray | None = None

    @property
    def footprint(self) -> np.ndarray:
        """Vertices under the cartilage footprint (samples and misses)."""
        return (self.category != OUTSIDE_FOOTPRINT) & (self.category != NO_NORMAL)

    def counts(self) -> dict:
        """Number of vertices in every category, by name."""
        found = np.bincount(self.category, minlength=len(CATEGORY_NAMES))
        return {name: int(found[code]) for code, name in enumerate(CATEGORY_NAMES)}


def solid_thickness_along_normals(origins, directions, solid_vertices, solid_faces, *, max_gap=0.5,
                                  max_distance=10.0, wall_angle_deg=60.0, solid_face_normals=None,
                                  bone_vertices=None, bone_faces=None, caster=None,
                                  bone_caster=None) -> SolidThickness:
    """Thickness of a closed solid along rays from bone vertices (the rule of this module).

    Parameters
    ----------
    origins : (n, 3) float ndarray
        Bone vertices.
    directions : (n, 3) float ndarray
        Unit bone normals pointing out of the bone; zero rows are ``NO_NORMAL``.
    solid_vertices : (p, 3) float ndarray
    solid_faces : (q, 3) int ndarray
        Closed cartilage solid, normals pointing out of it.
    max_gap : float
        Largest gap between the bone and the solid still under the footprint.
    max_distance : float
        Longest thickness; a ray that has not left the solid by then is ``NO_EXIT``.
    wall_angle_deg : float
        A ray leaving through a face inclined more than this to it is ``SIDE_WALL``.
    solid_face_normals : (q, 3) float ndarray, optional
        Unit face normals at scale for the wall test (default: the raw face normals).
    bone_vertices, bone_faces : ndarray, optional
        The bone, for the ``CROSSES_BONE`` test (skipped when not given).
    caster, bone_caster : RayCaster, optional
        Prebuilt casters for the solid and the bone.

    Returns
    -------
    SolidThickness

    Examples
    --------
    A 2 mm slab (a box) standing on a bone plane z = 0, rays up from three bone points:
    under the slab, beyond its rim, and under it but 0.3 mm below a lifted slab.

    >>> import trimesh
    >>> slab = trimesh.creation.box(extents=(4, 4, 2)); _ = slab.apply_translation((0, 0, 1))
    >>> up = np.tile([0.0, 0.0, 1.0], (3, 1))
    >>> r = solid_thickness_along_normals(np.array([[0.5, 0.5, 0], [3, 0, 0], [0, 0, -0.3]]), up,
    ...                                   slab.vertices, slab.faces)
    >>> np.round(r.thickness, 9).tolist(), [CATEGORY_NAMES[c] for c in r.category]
    ([2.0, nan, 2.0], ['sample', 'outside_footprint', 'sample'])
    """
    origins = np.asarray(origins, dtype=np.float64)
    directions = np.asarray(directions, dtype=np.float64)
    solid_vertices = np.asarray(solid_vertices, dtype=np.float64)
    solid_faces = np.asarray(solid_faces, dtype=np.int64)
    n = len(origins)
    caster = caster or RayCaster(solid_vertices, solid_faces)
    raw_normals = triangle_normals(solid_vertices, solid_faces)
    if solid_face_normals is None:
        length = np.linalg.norm(raw_normals, axis=1, keepdims=True)
        solid_face_normals = np.divide(raw_normals, length, out=np.zeros_like(raw_normals), where=length > 0)

    category = np.full(n, OUTSIDE_FOOTPRINT, dtype=np.int8)
    thickness = np.full(n, np.nan)
    entry = np.full(n, np.nan)
    depth_inside = np.full(n, np.nan)
    cast = np.flatnonzero(np.linalg.norm(directions, axis=1) > 0)
    category[np.setdiff1d(np.arange(n), cast)] = NO_NORMAL

    def leaves(face, rows):
        return np.einsum("ij,ij->i", raw_normals[face], directions[rows]) > 0

    # Cast without a limit, so that a vertex inside a solid thicker than max_distance is told from
    # one off the footprint: it leaves the solid farther on (before, it read as off the footprint, and
    # a max_mm below the cartilage's thickness shrank the footprint instead of cutting its rays short).
    distance, face = caster.first_hit(origins[cast], directions[cast])
    first_face = np.full(n, -1, dtype=np.int64)
    exits_beyond = np.zeros(n, dtype=bool)
    far = (face >= 0) & ~(distance <= max_gap + max_distance)
    far_rows, far_face = cast[far], face[far]
    far_leaving = leaves(far_face, far_rows)
    category[far_rows[far_leaving]] = NO_EXIT
    exits_beyond[far_rows[far_leaving]] = True
    first_face[far_rows[far_leaving]] = far_face[far_leaving]
    face[far] = -1  # the rest, as within the limit before: entering too far away is off the footprint
    hit = face >= 0
    rows, distance, face = cast[hit], distance[hit], face[hit]
    first_face[rows] = face
    leaving = leaves(face, rows)
    # (1) on or inside the solid: the entry is the vertex itself, this crossing is the exit.
    # A vertex on the articular surface itself (leaving at 0) is where the cartilage has ended.
    leaving_at_once = leaving & (distance <= 0.0)
    leaving &= ~leaving_at_once
    inside_rows, exit_face, exit_distance = rows[leaving], face[leaving], distance[leaving]
    entry[inside_rows] = 0.0
    # (1) entering within max_gap: look for the exit past the entry.
    entering = ~leaving & ~leaving_at_once & (distance <= max_gap)
    gap_rows, gap_entry = rows[entering], distance[entering]
    entry[gap_rows] = gap_entry
    restart = origins[gap_rows] + (gap_entry + RESTART_MM)[:, None] * directions[gap_rows]
    second, second_face = caster.first_hit(restart, directions[gap_rows])
    beyond = (second_face >= 0) & ~(second <= max_distance)
    exits_beyond[gap_rows[beyond][leaves(second_face[beyond], gap_rows[beyond])]] = True
    second_face[beyond] = -1  # not left within max_distance, as before
    found = second_face >= 0
    category[gap_rows[~found]] = NO_EXIT
    twice = found.copy()
    twice[found] = ~leaves(second_face[found], gap_rows[found])
    category[gap_rows[twice]] = ENTERS_TWICE
    ok = found & ~twice
    rows = np.concatenate([inside_rows, gap_rows[ok]])
    exit_face = np.concatenate([exit_face, second_face[ok]])
    exit_distance = np.concatenate([exit_distance, gap_entry[ok] + RESTART_MM + second[ok]])
    at_restart = np.concatenate([np.zeros(len(inside_rows), dtype=bool), second[ok] <= 0.0])
    length = exit_distance - entry[rows]

    status = np.full(len(rows), SAMPLE, dtype=np.int8)
    status[length > max_distance] = NO_EXIT
    exits_beyond[rows[length > max_distance]] = True
    raw_cos = np.einsum("ij,ij->i", raw_normals[exit_face], directions[rows]) / np.maximum(
        np.linalg.norm(raw_normals[exit_face], axis=1), np.finfo(float).tiny)
    grazing = at_restart | (raw_cos < np.sin(np.radians(GRAZING_DEG)))
    status[(status == SAMPLE) & grazing] = GRAZING
    cos_limit = np.cos(np.radians(wall_angle_deg))
    wall = np.einsum("ij,ij->i", solid_face_normals[exit_face], directions[rows]) < cos_limit
    status[(status == SAMPLE) & wall] = SIDE_WALL
    if bone_vertices is not None:
        bone_caster = bone_caster or RayCaster(bone_vertices, bone_faces)
        start = origins[rows] + BONE_CLEARANCE_MM * directions[rows]
        bone_distance, _ = bone_caster.first_hit(start, directions[rows], max_distance + max_gap)
        crosses = bone_distance + BONE_CLEARANCE_MM < exit_distance  # NaN compares False
        status[(status == SAMPLE) & crosses] = CROSSES_BONE
    category[rows] = status
    sample = rows[status == SAMPLE]
    thickness[sample] = length[status == SAMPLE]

    # How deep the bone sits inside the solid where it does: the entry behind the vertex.
    if len(inside_rows):
        back, back_face = caster.first_hit(origins[inside_rows], -directions[inside_rows], max_distance)
        entered = back_face >= 0
        entered[entered] = ~leaves(back_face[entered], inside_rows[entered])  # seen backwards: an entry face
        depth_inside[inside_rows[entered]] = back[entered]
    result = SolidThickness(thickness, category, entry, depth_inside, first_face, exits_beyond)
    first_face[~result.footprint] = -1
    return result
