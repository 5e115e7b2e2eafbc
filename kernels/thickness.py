"""``thickness``: cartilage thickness at every vertex of the bone (Ateshian et al. 1991, Fig. 4).

Thickness at a point of the bone surface is the length of the segment along the
bone normal from that point to the cartilage surface; the alternative definition
starts on the cartilage and follows its (inverted) normal down to the bone.
``method: nearest`` measures the distance to the nearest point of the other
surface instead (pyKNEEr and most MRI tools), for comparison.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.kernels._raycast import RayCaster
from cartpipe.kernels._topology import directed_edges
from cartpipe.kernels._geometry import vertex_normals
from cartpipe.kernels._closest_point import TriangleMeshIndex
from cartpipe.kernels.largest_component import face_components

# A ray re-crossing its own surface closer than this to its origin is taken to be
# grazing the faces around its vertex, not passing through the surface elsewhere.
SELF_CLEARANCE_MM = 0.01


@dataclass(frozen=True)
class RayThickness:
    """Per-vertex result of :func:`normal_ray_thickness`.

    Attributes
    ----------
    thickness : (n,) float ndarray
        Distance to the first hit along the ray, NaN where the ray missed.
    hit_face : (n,) int ndarray
        Face of the target surface that was hit, -1 for a miss.
    hit_behind : (n,) bool ndarray
        The forward ray missed but the opposite ray hits the target within the limit:
        the target lies on the wrong side of the vertex (noise at the rim, or an
        inverted normal).
    cast : (n,) bool ndarray
        Vertices that had a normal and so got a ray.
    occluded : (n,) bool ndarray
        The ray crossed the measured surface itself before reaching the target (near
        a thin, curved rim): the segment is not inside the cartilage, so it is a miss.
    """

    thickness: np.ndarray
    hit_face: np.ndarray
    hit_behind: np.ndarray
    cast: np.ndarray
    occluded: np.ndarray

    @property
    def n_rays(self) -> int:
        return int(self.cast.sum())

    @property
    def n_misses(self) -> int:
        return int((self.cast & np.isnan(self.thickness)).sum())


def normal_ray_thickness(vertices, faces, target_vertices, target_faces, *, max_distance=10.0,
                         direction_sign=1.0, caster=None, self_caster=None,
                         check_occlusion=True) -> RayThickness:
    """Distance from every vertex along its normal to the first hit on a target surface.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
        Surface the thickness is measured on (the bone, normally).
    faces : (m, 3) int ndarray
        Consistently wound; the normals it implies must point towards the target.
    target_vertices : (p, 3) float ndarray
    target_faces : (q, 3) int ndarray
        Surface the rays must reach (the cartilage, normally).
    max_distance : float
        Hits farther than this count as misses.
    direction_sign : float or (n,) float ndarray
        +1 casts along the normal, -1 against it (per vertex when an array).
    caster : RayCaster, optional
        A prebuilt caster for the target (reuse it across calls).
    self_caster : RayCaster, optional
        A prebuilt caster for the measured surface itself.
    check_occlusion : bool
        Turn hits into misses when the ray first crosses the measured surface itself
        (farther than :data:`SELF_CLEARANCE_MM` from its origin): Ateshian's segment
        must lie in the cartilage, not pass through the bone.

    Returns
    -------
    RayThickness

    Examples
    --------
    A flat bone patch 2 mm under a flat cartilage patch:

    >>> v = np.array([[0., 0, 0], [10, 0, 0], [0, 10, 0]]); f = np.array([[0, 1, 2]])
    >>> r = normal_ray_thickness(v, f, v + [0, 0, 2], f)
    >>> np.round(r.thickness, 9).tolist()
    [2.0, 2.0, 2.0]
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    caster = caster or RayCaster(target_vertices, target_faces)
    directions = vertex_normals(vertices, faces) * np.reshape(direction_sign, (-1, 1))
    cast = np.linalg.norm(directions, axis=1) > 0
    thickness = np.full(len(vertices), np.nan)
    hit_face = np.full(len(vertices), -1, dtype=np.int64)
    thickness[cast], hit_face[cast] = caster.first_hit(vertices[cast], directions[cast], max_distance)
    # Only the forward misses are re-cast backwards: cheap when the orientation is right,
    # and enough to tell an inverted normal from a missing target.
    missed = cast & (hit_face < 0)
    backward, _ = caster.first_hit(vertices[missed], -directions[missed], max_distance)
    hit_behind = np.zeros(len(vertices), dtype=bool)
    hit_behind[missed] = np.isfinite(backward)
    occluded = np.zeros(len(vertices), dtype=bool)
    if check_occlusion:
        hit = np.flatnonzero(hit_face >= 0)
        self_caster = self_caster or RayCaster(vertices, faces)
        start = vertices[hit] + SELF_CLEARANCE_MM * directions[hit]
        self_distance, _ = self_caster.first_hit(start, directions[hit], max_distance)
        occluded[hit] = self_distance + SELF_CLEARANCE_MM < thickness[hit]  # NaN compares False
        thickness[occluded], hit_face[occluded] = np.nan, -1
    return RayThickness(thickness, hit_face, hit_behind, cast, occluded)


def inverted_components(result: RayThickness, vertex_component: np.ndarray) -> np.ndarray:
    """Components whose rays hit the target more often backwards than forwards.

    Parameters
    ----------
    result : RayThickness
    vertex_component : (n,) int ndarray
        Connected-component label of every vertex.

    Returns
    -------
    (k,) int ndarray
        Labels of the components whose normals point away from the target.
    """
    n = int(vertex_component.max()) + 1 if len(vertex_component) else 0
    forward = np.bincount(vertex_component, weights=np.isfinite(result.thickness), minlength=n)
    behind = np.bincount(vertex_component, weights=result.hit_behind, minlength=n)
    return np.flatnonzero(behind > forward)


def nearest_thickness(points, target_vertices, target_faces, *, max_distance=10.0):
    """Distance from every point to the nearest point of a target surface (NaN beyond the limit).

    Parameters
    ----------
    points : (n, 3) float ndarray
    target_vertices : (p, 3) float ndarray
    target_faces : (q, 3) int ndarray
    max_distance : float

    Returns
    -------
    distance : (n,) float ndarray
    closest_face : (n,) int ndarray
        -1 where the distance exceeds ``max_distance``.
    """
    found = TriangleMeshIndex(target_vertices, target_faces).exact(np.asarray(points, dtype=np.float64),
                                                                with_nearest_vertex=False)
    distance = np.array(found.distance, dtype=np.float64)
    closest_face = np.array(found.face, dtype=np.int64)
    far = ~(distance <= max_distance)
    distance[far] = np.nan
    closest_face[far] = -1
    return distance, closest_face


def repeated_directed_edges(faces: np.ndarray, n_vertices: int) -> int:
    """How many directed edges occur more than once: two faces walking an edge the same way.

    That is what flipped winding (or a duplicated face) looks like; a consistently
    wound manifold walks each interior edge once in each direction. One integer key
    per directed edge and a sort: ~0.05 s on 300k faces.

    Examples
    --------
    >>> repeated_directed_edges(np.array([[0, 1, 2], [0, 1, 3]]), 4)
    1
    """
    directed = directed_edges(faces)
    keys = np.sort(directed[:, 0] * np.int64(n_vertices) + directed[:, 1])
    return int(np.count_nonzero(keys[1:] == keys[:-1]))


def vertex_components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Connected-component label of every vertex (-1 for vertices no face uses)."""
    labels = np.full(n_vertices, -1, dtype=np.int64)
    labels[faces] = face_components(faces, n_vertices)[:, None]
    return labels


@kernel(
    "thickness",
    pops=[
        Input("cartilage", description="articular cartilage surface, normals pointing away from the bone"),
        Input("bone", description="subchondral bone surface, normals pointing towards the cartilage"),
    ],
    pushes=[
        Output("cartilage", like="cartilage", adds_fields=("thickness",), fields_when={"from": "cartilage"},
               description="the cartilage; with from: cartilage it carries `thickness` (mm, NaN = miss)"),
        Output("bone", like="bone", adds_fields=("thickness",), fields_when={"from": "bone"},
               description="the bone; with from: bone (default) it carries `thickness` (mm, NaN = miss)"),
        Output("thickness_miss_fraction", unit="%", description="share of the rays that found no surface"),
        Output("thickness_rays", unit="count", description="rays cast (vertices measured)"),
    ],
    params=[
        Param("from", str, "bone", description="surface whose vertices are measured", choices=("bone", "cartilage")),
        Param("method", str, "ray", description="ray: along the normal (Ateshian 1991); nearest: closest point",
              choices=("ray", "nearest")),
        Param("max_mm", float, 10.0, description="hits farther than this are misses (NaN)", unit="mm",
              min=0, exclusive_min=True),
        Param("normals", str, "as_is",
              description="as_is: trust the orientation (refuse an inverted one); flip: reverse it; "
                          "auto: reverse the components whose rays hit only backwards, with a warning",
              choices=("as_is", "flip", "auto")),
    ],
)
def thickness(ctx, cartilage, bone, **params):
    """Cartilage thickness at every vertex of the bone, along the bone normal.

    For each vertex of the bone (``from: bone``, Ateshian et al. 1991) a ray is
    cast along the area-weighted vertex normal, which by convention points out of
    the bone towards the cartilage; the thickness is the distance to the first
    cartilage triangle it crosses. With ``from: cartilage`` the rays start at the
    cartilage vertices and follow the inverted cartilage normal down to the bone
    (Ateshian's alternative definition). ``method: nearest`` takes the distance to
    the nearest point of the other surface instead (what pyKNEEr and most MRI
    tools report); it is never longer than the ray value.

    Rays that hit nothing, hit farther than ``max_mm``, or cross the measured
    surface itself before the other one (near a thin, curved rim a ray can leave the
    cartilage through the bone) get NaN (never 0) and are counted in
    ``thickness_miss_fraction`` (% of the rays cast). A closed bone
    has many such rays (its far side has no cartilage over it); the statistics of
    ``thickness_stats`` ignore them. The rays use Embree (a BVH; 300k rays take
    about 0.3 s) and the distances are recomputed in double precision.

    Orientation is checked, not guessed: for every connected component of the
    measured surface, forward misses are re-cast backwards; when more rays of a
    component hit backwards than forwards its normals point away from the other
    surface. With ``normals: as_is`` (default) that is an error, ``flip`` reverses
    all normals, ``auto`` reverses those components and warns.

    The measured mesh gets the vertex field ``thickness`` (mm). The stack keeps its
    order: cartilage, then bone, so with ``from: cartilage`` put ``swap`` before
    ``thickness_stats`` or ``render_map``. (``cartpipe validate`` cannot yet tell
    which of the two meshes carries the field; running on the other one stops with
    "has no vertex field 'thickness'".)
    """
    source_name, measured, target = (("bone", bone, cartilage) if params["from"] == "bone"
                                     else ("cartilage", cartilage, bone))
    method, max_mm, normals = params["method"], params["max_mm"], params["normals"]
    if method == "nearest":
        values, _ = nearest_thickness(measured.vertices, target.vertices, target.faces, max_distance=max_mm)
        n_rays, n_misses = measured.n_vertices, int(np.isnan(values).sum())
        ctx.note(method="nearest")
    else:
        values, n_rays, n_misses = _ray_thickness(ctx, source_name, measured, target, max_mm, normals)
    ctx.note(rays=n_rays, misses=n_misses, measured=source_name, max_mm=max_mm)
    if n_rays == 0:
        raise KernelError(f"{source_name} mesh {measured.label!r} has no vertex with a normal",
                          hint="the mesh has no non-degenerate faces")
    if n_misses == n_rays:
        raise KernelError(
            f"no ray from the {source_name} reached the other surface within {max_mm:g} mm",
            hint="check that the two meshes are registered (same frame, same units) or raise max_mm")
    miss_percent = 100.0 * n_misses / n_rays
    measured = measured.with_fields(vertex={"thickness": values}, step=f"thickness ({method} from {source_name})")
    if source_name == "bone":
        return cartilage, measured, miss_percent, n_rays
    return measured, bone, miss_percent, n_rays


def _ray_thickness(ctx, source_name, measured, target, max_mm, normals):
    repeated = repeated_directed_edges(measured.faces, measured.n_vertices)
    if repeated:
        raise KernelError(
            f"{source_name} mesh {measured.label!r} has {repeated} edges with inconsistent winding (or "
            "duplicated faces), so its vertex normals are meaningless there",
            hint="re-orient the faces coherently (e.g. MeshLab 'Re-Orient all faces coherently') first")
    # Bone normals point towards the cartilage; cartilage normals point away from the bone.
    sign = np.full(measured.n_vertices, 1.0 if source_name == "bone" else -1.0)
    if normals == "flip":
        sign = -sign
    casters = {"caster": RayCaster(target.vertices, target.faces),
               "self_caster": RayCaster(measured.vertices, measured.faces)}
    args = (measured.vertices, measured.faces, target.vertices, target.faces)
    result = normal_ray_thickness(*args, max_distance=max_mm, direction_sign=sign, **casters)
    components = vertex_components(measured.faces, measured.n_vertices)
    inverted = inverted_components(result, np.maximum(components, 0))
    if len(inverted):
        flipped = np.isin(components, inverted)
        message = (f"{len(inverted)} of {components.max() + 1} components of the {source_name} mesh "
                   f"({int(flipped.sum())} vertices) have normals pointing away from the other surface: "
                   f"{int(result.hit_behind[flipped].sum())} of their rays hit it backwards, "
                   f"{int(np.isfinite(result.thickness[flipped]).sum())} forwards")
        if len(inverted) == components.max() + 1:
            message += "; all of it points away: check that the cartilage and bone input files are not swapped"
        if normals == "flip":
            raise KernelError(message, hint="with `normals: flip` these point the wrong way: use `normals: as_is` "
                                            "or `normals: auto`")
        if normals == "as_is":
            raise KernelError(message, hint="fix the mesh orientation, or set `normals: flip` "
                                            "(all) or `normals: auto` (just those components)")
        ctx.warn(message + "; reversed them (normals: auto)")
        sign[flipped] = -sign[flipped]
        result = normal_ray_thickness(*args, max_distance=max_mm, direction_sign=sign, **casters)
    ctx.note(method="ray", hits_behind=int(result.hit_behind.sum()), occluded=int(result.occluded.sum()),
             components_reversed=len(inverted))
    return result.thickness, result.n_rays, result.n_misses
