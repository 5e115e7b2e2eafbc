"""Thickness between two open surfaces (a scanned articular surface over its bone), along the normals at a scale.

The method
----------
For every vertex of the measured surface (the bone, by default; Ateshian et al. 1991) a
ray is cast along its normal, taken at ``normal_radius_mm``
(:func:`cartpipe.geometry.normals.vertex_normals_at_scale`) so that scanner noise does not
tilt it. With ``positions: at_scale`` (``auto`` for open scans) the ray's two ends are taken
on both surfaces at the same scale too (:func:`cartpipe.geometry.positions.surface_at_scale`).
The thickness is the distance to the first crossing with the other surface
(:func:`cartpipe.geometry.thickness.rays.normal_ray_thickness`).

A vertex is under the footprint when its ray meets the other surface forwards or backwards
within ``max_distance``, or forwards beyond it over the vertex (:func:`_beyond_max_distance`);
the rest (a closed bone's far side) are no rays at all. A footprint ray is a miss (NaN,
never 0) when it

- crosses the measured surface itself first (``occluded``: a thin, curved rim),
- meets the other surface only behind the vertex (``hits_behind``),
- starts on the other surface (``starts_on_cartilage``: ``split_solid``'s shared border),
- meets it on a face steeper than ``wall_angle_deg`` to the ray (``side_wall``),
- meets it only beyond ``max_distance`` (``beyond_max_mm``).

A ray that meets the other surface, within ``max_distance`` or beyond it, but not over its
vertex (:func:`_over_the_vertex`: past the cartilage's edge, onto cartilage over another part
of the bone) is off the footprint (``hits_over_another_part``), whatever ``max_distance`` is.

Orientation is checked, not guessed: per connected component of the measured surface,
when more rays hit backwards than forwards its normals point away from the other surface
(``normals``: ``as_is`` refuses, ``flip`` reverses all, ``auto`` reverses those components).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.input_error import InputError
from cartpipe.geometry.normals import face_normals_at_scale, vertex_normals_at_scale
from cartpipe.geometry.positions import surface_at_scale
from cartpipe.geometry.raycast import RayCaster
from cartpipe.geometry.thickness.checks import (
    INTERPENETRATION_SHARE,
    refuse_inconsistent_winding,
    refuse_small_footprint,
    shared_vertices,
    vertex_components,
)
from cartpipe.geometry.thickness.rays import (SELF_CLEARANCE_MM, inverted_components, normal_ray_thickness,
                                              side_wall_hits)
from cartpipe.geometry.areas import normal_lengths, triangle_normals
from cartpipe.geometry.vertex_geometry import vertex_areas

#: What the counts of :attr:`OpenSurfaceThickness.counts` mean.
CATEGORY_MEANINGS = {
    "outside_footprint": "the ray meets the cartilage neither forwards nor backwards within max_mm "
                         "(e.g. a closed bone's far side): not under the cartilage, no ray",
    "hits_behind": "the cartilage lies behind the vertex (it dips under the bone at the rim): a miss, NaN",
    "occluded": "the ray crosses the measured surface itself before the other one (thin curved rim): a miss, NaN",
    "starts_on_cartilage": "the vertex is a vertex of the other surface (split_solid's shared border): a miss, NaN",
    "side_wall": "the ray meets the other surface on a face steeper than wall_angle_deg to it (a tissue flap's "
                 "wall or the rim's edge, not the articular surface over the vertex): a miss, NaN",
    "beyond_max_mm": "the ray meets the cartilage forwards only farther than max_mm, over the vertex (crossing "
                     "no bone first, the cartilage's normal there leading back to it): cartilage thicker than "
                     "max_mm, or the files' units: a miss, NaN",
    "hits_over_another_part": "the ray meets the cartilage within max_mm but not over the vertex (it passed the "
                              "cartilage's edge and met cartilage over another part of the bone): counted with "
                              "outside_footprint, no ray",
}


@dataclass(frozen=True)
class OpenSurfaceThickness:
    """Result of :func:`open_surface_thickness`.

    Attributes
    ----------
    thickness : (n,) float ndarray
        Per vertex of the measured surface, mm; NaN for misses and vertices outside the footprint.
    footprint : (n,) bool ndarray
        Vertices whose ray met the other surface (forwards or backwards): the rays of the map.
    counts : dict of str to int
        Rays per category of :data:`CATEGORY_MEANINGS`.
    components_reversed : int
        Components whose normals were reversed (``normals="auto"``).
    reversed_message : str or None
        What was reversed and why, for a warning.
    directions, raw_directions : (n, 3) float ndarray
        The ray directions used and the raw one-ring normals, signed alike.
    hit_face : (n,) int ndarray
        The face of the other surface each ray with a thickness meets (-1 for the NaN values):
        which part of a surface in several parts (two plateaus) a vertex measures.
    """

    thickness: np.ndarray
    footprint: np.ndarray
    counts: dict
    components_reversed: int
    reversed_message: str | None
    directions: np.ndarray
    raw_directions: np.ndarray
    hit_face: np.ndarray | None = None

    @property
    def n_rays(self) -> int:
        return int(self.footprint.sum())

    @property
    def n_misses(self) -> int:
        return int((self.footprint & np.isnan(self.thickness)).sum())


def open_surface_thickness(vertices, faces, target_vertices, target_faces, *, measured="bone",
                           max_distance=10.0, normals="as_is", normal_radius_mm=1.0, positions="auto",
                           wall_angle_deg=60.0, operators=(None, None), face_normals=None, face_areas=None,
                           edge_table=None, labels=("bone", "cartilage")) -> OpenSurfaceThickness:
    """Thickness at every vertex of an open surface along its normals to the other surface (the rule above).

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        The measured surface, consistently wound.
    target_vertices : (p, 3) float ndarray
    target_faces : (q, 3) int ndarray
        The other surface.
    measured : {"bone", "cartilage"}
        Which one is measured: bone normals point towards the cartilage, cartilage normals away from the bone.
    max_distance : float
        Hits farther than this (mm) are misses.
    normals : {"as_is", "flip", "auto"}
        Orientation policy (module docstring).
    normal_radius_mm : float
        Scale of the normals (and, at scale, of the positions).
    positions : {"auto", "at_scale", "as_is"}
        ``auto`` and ``at_scale`` take the ray ends on both surfaces at ``normal_radius_mm``.
    wall_angle_deg : float
        Steepest hit face still taken as the articular surface over the vertex (90: never a wall).
    operators : pair of AveragingOperator, callable or None
        :func:`cartpipe.geometry.normals.averaging_operator` of the measured and the other surface
        (or callables returning them, e.g. mesh facts, called once), when the caller keeps them.
    face_normals, face_areas : (m, 3) and (m,) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_normals` and areas of ``faces``, when the caller has
        them (``mesh.face_normal_vectors``, ``mesh.face_areas``).
    edge_table : (edge_of, edges), optional
        :func:`cartpipe.geometry.topology.edge_table` of ``faces`` (``mesh.edge_table``), when the
        caller has it: the winding check and the components then need no sort of their own.
    labels : (str, str)
        Labels of the measured and the other surface, for messages.

    Returns
    -------
    OpenSurfaceThickness

    Raises
    ------
    InputError
        Inconsistent winding, no normals, normals pointing away (``as_is``/``flip``), too small a
        footprint (from the bone), or interpenetrating surfaces.

    Examples
    --------
    A flat bone 2 mm under a larger flat cartilage patch:

    >>> x, y = np.meshgrid(np.arange(0, 5, 0.5), np.arange(0, 5, 0.5))
    >>> v = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)]); i = np.arange(x.size).reshape(x.shape)
    >>> a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    >>> f = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    >>> r = open_surface_thickness(v, f, 2 * v - [2.5, 2.5, -2], f)
    >>> round(float(np.nanmax(np.abs(r.thickness - 2.0))), 9), r.n_misses
    (0.0, 0)
    """
    measured_label, target_label = labels
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    target_faces = np.asarray(target_faces, dtype=np.int64)
    edge_of, edges = (None, None) if edge_table is None else edge_table
    refuse_inconsistent_winding(faces, len(vertices), what=f"{measured} mesh {measured_label!r}", edge_of=edge_of)
    face_normals = triangle_normals(vertices, faces) if face_normals is None else face_normals
    raw = vertex_normals_at_scale(vertices, faces, 0.0, face_normals=face_normals)
    if not np.any(raw):
        raise InputError(f"{measured} mesh {measured_label!r} has no vertex with a normal",
                         hint="the mesh has no non-degenerate faces")
    at_scale = positions in ("auto", "at_scale")
    # The two surfaces' diffusion passes are independent sparse products that release the GIL.
    original_target = np.asarray(target_vertices, dtype=np.float64)
    # Bone normals point towards the cartilage; cartilage normals point away from the bone.
    sign = np.full(len(vertices), 1.0 if measured == "bone" else -1.0)
    if normals == "flip":
        sign = -sign
    # The two surfaces are prepared side by side: their diffusion passes (sparse products) and
    # sorts release the GIL, so on two cores the second surface costs little extra time.
    # While the rays are cast (Embree releases the GIL too) the worker takes what they do not
    # change: the other surface's face normals at scale (the side-wall test reads them row by
    # row: the same numbers as for the hit faces alone) and area, the shared vertices and the
    # components.
    with ThreadPoolExecutor(max_workers=1) as pool:
        target = pool.submit(_prepared, original_target, target_faces, normal_radius_mm, operators[1], None, at_scale)
        target_facts = pool.submit(lambda: _target_facts(target.result(), target_faces, normal_radius_mm))
        shared = pool.submit(shared_vertices, vertices, original_target)
        component_labels = pool.submit(vertex_components, faces, len(vertices), edges)
        used, origins, self_caster, _ = _prepared(vertices, faces, normal_radius_mm, operators[0], raw, at_scale)
        target_normals, target_vertices, caster, target_face_normals = target.result()
        casters = {"caster": caster, "self_caster": self_caster}
        args = (origins, faces, target_vertices, target_faces)
        result = normal_ray_thickness(*args, max_distance=max_distance, direction_sign=sign, normals=used,
                                      **casters)
        target_face_normals_at_scale, target_area = target_facts.result()
        shared, components = shared.result(), component_labels.result()
    inverted = inverted_components(result, np.maximum(components, 0))
    message = None
    if len(inverted):
        flipped = np.isin(components, inverted)
        message = (f"{len(inverted)} of {components.max() + 1} components of the {measured} mesh "
                   f"({int(flipped.sum())} vertices) have normals pointing away from the other surface: "
                   f"{int(result.hit_behind[flipped].sum())} of their rays hit it backwards, "
                   f"{int(np.isfinite(result.thickness[flipped]).sum())} forwards")
        if len(inverted) == components.max() + 1:
            message += "; all of it points away: check that the cartilage and bone input files are not swapped"
        if normals == "flip":
            raise InputError(message, hint="with `normals: flip` these point the wrong way: use `normals: as_is` "
                                           "or `normals: auto`")
        if normals == "as_is":
            raise InputError(message, hint="fix the mesh orientation, or set `normals: flip` (all) or `normals: "
                                           "auto` (just those components); thickness.yaml and "
                                           "thickness-multipart.yaml take --set normals=flip or normals=auto")
        message += "; reversed them (normals: auto)"
        sign[flipped] = -sign[flipped]
        result = normal_ray_thickness(*args, max_distance=max_distance, direction_sign=sign, normals=used,
                                      **casters)
    values = result.thickness.copy()
    # A ray from a vertex that is also a vertex of the target (where split_solid's two surfaces meet)
    # starts on its own target and would read 0: it is not a thickness.
    starts_on_target = shared & result.cast
    values[starts_on_target] = np.nan
    directions = sign[:, None] * used
    side_wall = side_wall_hits(values, result.hit_face, directions, target_face_normals_at_scale.__getitem__,
                               wall_angle_deg)
    values[side_wall] = np.nan
    # A hit within max_distance must lie over its vertex too, as one beyond it must (a ray past the
    # cartilage's edge meets cartilage over another part of the bone): off the footprint, as there.
    if edges is None:
        from cartpipe.geometry.topology import edge_table as _edge_table

        edges = _edge_table(faces, len(vertices))[1]
    elsewhere = _hits_over_another_part(values, edges, lambda rows: ~_over_the_vertex(
        origins[rows], directions[rows], values[rows], result.hit_face[rows], caster, self_caster, landing=False))
    values[elsewhere] = np.nan
    footprint = result.cast & ~elsewhere & (np.isfinite(result.thickness) | result.occluded | result.hit_behind
                                            | starts_on_target)
    beyond = _beyond_max_distance(result.cast & ~footprint, origins, directions, caster, self_caster, max_distance)
    footprint |= beyond
    n_rays = int(footprint.sum())
    if measured == "bone" and n_rays:
        if face_areas is None:
            face_areas = normal_lengths(face_normals) / 2.0  # = triangle_areas
        refuse_small_footprint(float(vertex_areas(vertices, faces, face_areas)[footprint].sum()), target_area,
                               cartilage=target_label, bone=measured_label)
    behind = int((footprint & result.hit_behind).sum())
    if n_rays and behind > INTERPENETRATION_SHARE * n_rays:
        raise InputError(
            f"at {100 * behind / n_rays:.0f} % of the {measured} vertices under the other surface the rays meet "
            "it behind the vertex: the cartilage and the bone interpenetrate",
            hint="check the registration of the two scans (same frame, same units), or that the cartilage "
                 "scan is the articular surface and not the bone side")
    counts = {"hits_behind": behind, "occluded": int(result.occluded.sum()),
              "starts_on_cartilage": int(starts_on_target.sum()), "side_wall": int(side_wall.sum()),
              "beyond_max_mm": int(beyond.sum()), "outside_footprint": int((result.cast & ~footprint).sum()),
              "hits_over_another_part": int(elsewhere.sum())}
    hit_face = np.where(np.isfinite(values), result.hit_face, -1)
    return OpenSurfaceThickness(values, footprint, counts, len(inverted), message, directions,
                                sign[:, None] * raw, hit_face)


def _beyond_max_distance(candidates, origins, directions, caster, self_caster, max_distance):
    """Rays of ``candidates`` that meet the other surface forwards only beyond ``max_distance`` over the vertex:
    misses under the footprint (a thicker layer, or the files' units), not vertices off it.

    The ray must cross no part of the measured surface first, and meet the other surface over
    the vertex (:func:`_over_the_vertex`).
    """
    beyond = np.zeros(len(candidates), dtype=bool)
    rows = np.flatnonzero(candidates)
    if not len(rows):
        return beyond
    far, face = caster.first_hit(origins[rows], directions[rows])
    ahead = np.isfinite(far) & (far > max_distance)
    rows, far, face = rows[ahead], far[ahead], face[ahead]
    if not len(rows):
        return beyond
    ray = directions[rows]
    own, _ = self_caster.first_hit(origins[rows] + SELF_CLEARANCE_MM * ray, ray)
    clear = ~(own + SELF_CLEARANCE_MM < far)  # NaN compares False
    rows, far, face = rows[clear], far[clear], face[clear]
    beyond[rows[_over_the_vertex(origins[rows], directions[rows], far, face, caster, self_caster)]] = True
    return beyond


#: A sample whose value differs from a neighbour's by more than this share of the larger is on a jump.
JUMP_SHARE = 0.25


def _hits_over_another_part(values, edges, elsewhere_of):
    """The samples whose hit is not over their vertex, testing only where the field is not smooth.

    A ray that passes the cartilage's edge and meets cartilage over another part of the bone
    reads a value unrelated to its neighbours': the field jumps (2 to 18 mm on the Lenhart
    femur), or a neighbour has no sample. So the samples on the footprint's edge or on a jump
    (a neighbour differing by more than :data:`JUMP_SHARE`) are tested (``elsewhere_of``, rows
    -> bool), then the untested samples next to every one that failed, until none fails: the
    inside of a run of such rays is reached from its edge. Where the layer's field is smooth
    (every other sample) no ray is cast: on a 300k-face layer 0.15 s.

    Parameters
    ----------
    values : (n,) float ndarray
        Per vertex, the thickness (NaN: no sample).
    edges : (E, 2) int ndarray
        The measured surface's undirected edges.
    elsewhere_of : callable
        Rows (int array) -> bool array, True where the hit is not over the vertex.

    Returns
    -------
    (n,) bool ndarray
    """
    sample = np.isfinite(values)
    first, second = edges[:, 0], edges[:, 1]
    with np.errstate(invalid="ignore"):
        jump = ~(np.abs(values[first] - values[second]) <= JUMP_SHARE * np.fmax(values[first], values[second]))
    todo = np.zeros(len(values), dtype=bool)
    todo[first[jump]] = True
    todo[second[jump]] = True
    todo &= sample
    tested = np.zeros(len(values), dtype=bool)
    elsewhere = np.zeros(len(values), dtype=bool)
    while todo.any():
        rows = np.flatnonzero(todo)
        tested[rows] = True
        failed = rows[elsewhere_of(rows)]
        elsewhere[failed] = True
        near = np.zeros(len(values), dtype=bool)
        near[failed] = True
        todo = np.zeros(len(values), dtype=bool)
        todo[second[near[first]]] = True
        todo[first[near[second]]] = True
        todo &= sample & ~tested
    return elsewhere


def _over_the_vertex(origins, directions, far, face, caster, self_caster, *, landing=True):
    """Whether each ray's hit on the other surface (at ``far``, on ``face``) lies over the ray's own vertex.

    From where the ray meets the other surface, the way back along that surface's normal must
    meet the measured surface no nearer than half the ray's length (the layer's far side is as
    far from its near side as the ray is long, to the cosine of a ray within 60 degrees of the
    layer's normal); where the way back passes the measured surface's border and meets nothing,
    the measured surface must nowhere be nearer to the hit than that. With ``landing`` (rays
    beyond ``max_distance``, whose footprint is in question), the way back must also land within
    half the ray's length of the vertex, or where it meets nothing its line pass that close. A
    closed bone's far side looks out or through the bone, a ray from a condyle's rim across the
    notch meets the other condyle, whose normal leads back to its own bone, and a ray that passes
    the cartilage's edge and runs on above the bone meets cartilage lying 1 mm over another part
    of it, 18 mm on (the Lenhart femur's subchondral patch at ``max_mm`` 20: nine such rays read
    16.4-19.7 mm where the layer is 2 mm thick): none is over its vertex.
    """
    corners = caster.vertices[caster.faces[face]]
    back = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    back /= np.maximum(np.linalg.norm(back, axis=1), np.finfo(float).tiny)[:, None]
    back *= -np.sign(np.einsum("ij,ij->i", back, directions))[:, None]  # towards the side the ray came from
    hit = origins + far[:, None] * directions
    returned, _ = self_caster.first_hit(hit, back)
    met = np.isfinite(returned)
    over = ~(returned < 0.5 * far)  # NaN compares False
    if landing:
        landed = hit + np.nan_to_num(returned)[:, None] * back
        # Past the measured surface's border the way back meets nothing: then its line must pass the vertex.
        offset = np.where(met, np.linalg.norm(landed - origins, axis=1),
                          np.linalg.norm(np.cross(origins - hit, back), axis=1))
        over &= offset < 0.5 * far
    past_border = np.flatnonzero(over & ~met)
    if len(past_border):
        from cartpipe.geometry.closest_point import TriangleMeshIndex

        nearest = TriangleMeshIndex(self_caster.vertices, self_caster.faces).closest_points(hit[past_border]).distance
        over[past_border] = nearest >= 0.5 * far[past_border]
    return over


def _target_facts(prepared, faces, radius):
    """The other surface's face normals at ``radius`` (from its vertex normals there) and its area."""
    normals, vertices, _, face_normals = prepared
    return (face_normals_at_scale(vertices, faces, radius, normals),
            float((normal_lengths(face_normals) / 2.0).sum()))


def _prepared(vertices, faces, radius, operator, raw, positions_at_scale):
    """Normals at ``radius``, the ray ends (at that scale too when ``positions_at_scale``), their caster,
    and the face normals (when ``raw`` is not given, else None).

    ``operator``: an AveragingOperator, a callable returning one (a mesh fact), or None.
    """
    operator = operator() if callable(operator) else operator
    face_normals = None
    if raw is None:
        face_normals = triangle_normals(vertices, faces)
        raw = vertex_normals_at_scale(vertices, faces, 0.0, face_normals=face_normals)
    if positions_at_scale:
        normals, positions = surface_at_scale(vertices, faces, radius, operator=operator, raw_normals=raw)
    else:
        normals = vertex_normals_at_scale(vertices, faces, radius, operator=operator)
        positions = np.asarray(vertices, np.float64)
    return normals, positions, RayCaster(positions, faces), face_normals
