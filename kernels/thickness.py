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
from cartpipe.geometry.normals import face_normals_at_scale, tilt_deg, vertex_normals_at_scale
from cartpipe.geometry.positions import surface_at_scale
from cartpipe.geometry.solid_thickness import CATEGORY_MEANINGS, solid_thickness_along_normals
from cartpipe.geometry.raycast import RayCaster
from cartpipe.geometry.topology import directed_edges
from cartpipe.geometry.vertex_geometry import vertex_areas, vertex_normals
from cartpipe.geometry.closest_point import TriangleMeshIndex
from cartpipe.geometry.areas import triangle_areas, triangle_normals
from cartpipe.geometry.components import face_components
from cartpipe.geometry.facing import bone_facing_faces
from cartpipe.geometry.enclosed_volume import enclosed_volume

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
                         check_occlusion=True, normals=None) -> RayThickness:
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
    normals : (n, 3) float ndarray, optional
        Unit normals of the measured surface (e.g. at a scale,
        :func:`cartpipe.geometry.normals.vertex_normals_at_scale`); default: the raw
        area-weighted vertex normals.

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
    if normals is None:
        normals = vertex_normals(vertices, faces)
    directions = np.asarray(normals, dtype=np.float64) * np.reshape(direction_sign, (-1, 1))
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


#: Defaults of the parameters added with the closed-solid rule and the normals at scale; filled in
#: for callers that pass the kernel's older parameter set (benchmarks, other kernels' tests).
SCALE_DEFAULTS = {"normal_radius_mm": 1.0, "positions": "auto", "max_gap_mm": 0.5, "wall_angle_deg": 60.0}
#: What the counts of the step notes mean for an open articular surface.
OPEN_SURFACE_CATEGORIES = {
    "outside_footprint": "the ray meets the cartilage neither forwards nor backwards within max_mm "
                         "(e.g. a closed bone's far side): not under the cartilage, no ray",
    "hits_behind": "the cartilage lies behind the vertex (it dips under the bone at the rim): a miss, NaN",
    "occluded": "the ray crosses the measured surface itself before the other one (thin curved rim): a miss, NaN",
    "starts_on_cartilage": "the vertex is a vertex of the other surface (split_solid's shared border): a miss, NaN",
    "side_wall": "the ray meets the other surface on a face steeper than wall_angle_deg to it (a tissue flap's "
                 "wall or the rim's edge, not the articular surface over the vertex): a miss, NaN",
}
#: Above this share of coincident vertices (both ways) the two inputs are the same surface.
IDENTICAL_SHARE = 0.9
#: Below this share of the cartilage having bone under it, the bone is not the cartilage's (or the two are swapped).
SMALLEST_FOOTPRINT_SHARE = 0.1
#: Above this share of the footprint's rays hitting the cartilage behind the bone, the surfaces interpenetrate.
INTERPENETRATION_SHARE = 0.2


@kernel(
    "thickness",
    pops=[
        Input("cartilage", description="articular cartilage surface (normals pointing away from the bone), "
                                       "or the closed cartilage solid of a segmentation"),
        Input("bone", description="subchondral bone surface, normals pointing towards the cartilage"),
    ],
    pushes=[
        Output("cartilage", like="cartilage", adds_fields=("thickness",), fields_when={"from": "cartilage"},
               description="the cartilage; with from: cartilage it carries `thickness` (mm, NaN = miss)"),
        Output("bone", like="bone", adds_fields=("thickness",), fields_when={"from": "bone"},
               description="the bone (under a closed solid: the bone faces under its footprint); with "
                           "from: bone (default) it carries `thickness` (mm, NaN = miss)"),
        Output("thickness_miss_fraction", unit="%",
               description="share of the rays under the cartilage footprint that gave no thickness"),
        Output("thickness_rays", unit="count", description="rays under the cartilage footprint"),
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
        Param("normal_radius_mm", float, SCALE_DEFAULTS["normal_radius_mm"], unit="mm", min=0,
              description="ray directions are the surface normals within this radius (0: each vertex's "
                          "own faces, which follow the scanner noise)"),
        Param("positions", str, SCALE_DEFAULTS["positions"], choices=("auto", "as_is", "at_scale"),
              description="at_scale: ray ends on both surfaces at normal_radius_mm too (removes scanner noise); "
                          "auto: at_scale for open scans, as_is for a closed solid"),
        Param("max_gap_mm", float, SCALE_DEFAULTS["max_gap_mm"], unit="mm", min=0,
              description="closed solid only: largest gap between bone and solid still under the footprint"),
        Param("wall_angle_deg", float, SCALE_DEFAULTS["wall_angle_deg"], unit="deg", min=0, max=90,
              description="a ray leaving a closed solid, or meeting an open surface, through a face steeper "
                          "than this to it (normals at normal_radius_mm) meets a side wall: a miss (90: never)"),
    ],
)
def thickness(ctx, cartilage, bone, **params):
    """Cartilage thickness at every vertex of the bone, along the bone normal.

    For each vertex of the bone (``from: bone``, Ateshian et al. 1991) a ray is
    cast along the bone normal, which by convention points out of the bone towards
    the cartilage; the thickness is the distance to the first cartilage triangle it
    crosses. With ``from: cartilage`` the rays start at the cartilage vertices and
    follow the inverted cartilage normal down to the bone (Ateshian's alternative
    definition). ``method: nearest`` takes the distance to the nearest point of the
    other surface instead (what pyKNEEr and most MRI tools report); it is never
    longer than the ray value.

    **Normals at a scale.** The ray direction at a vertex is the normal of the
    surface within ``normal_radius_mm`` (default 1 mm,
    :func:`cartpipe.geometry.normals.vertex_normals_at_scale`), not of its one ring of
    faces, which scanner noise tilts by several degrees (tens at the worst vertices).
    With ``positions: at_scale`` (the default for open scans) the ray's ends are taken
    on both surfaces at the same scale (:func:`cartpipe.geometry.positions.surface_at_scale`),
    so the noise of the two scans does not enter each value either. The step notes
    the angle between the used and the raw normals (``normal_tilt_deg``: median, p95, max).

    **A closed cartilage solid** (an MRI/CT segmentation; no ``split_solid`` needed):
    the rays start at the bone vertices under the solid's footprint and the thickness
    is the length of the ray inside the solid, by the rule of
    :mod:`cartpipe.geometry.solid_thickness` (footprint, side wall, exit). The bone faces
    whose three vertices are under the footprint are pushed as the bone, carrying the
    field. Rays that leave through the side wall (``wall_angle_deg``), do not leave the
    solid within ``max_mm``, cross the bone again or enter twice are misses; every
    category is counted in the step notes (``rays_by_category``).

    **An open articular surface** (a scan): a bone vertex is under the footprint when
    its ray meets the cartilage forwards or backwards within ``max_mm``. Misses there
    are rays that cross the bone itself before the cartilage (``occluded``: near a thin,
    curved rim a ray can leave the cartilage through the bone), hit it only behind the
    bone (``hits_behind``), or start on the cartilage itself (``starts_on_cartilage``:
    the border where ``split_solid``'s two surfaces meet). Bone vertices with nothing
    above or below (a closed bone's far side) are outside the footprint and not rays.

    Every miss is NaN (never 0); ``thickness_miss_fraction`` is the share of the
    footprint's rays that missed, and ``thickness_stats`` ignores NaN, so no miss ever
    reaches the minimum, maximum or percentiles. The rays use Embree (a BVH; 300k rays
    take about 0.3 s) and the distances are recomputed in double precision.

    **Wrong inputs stop with exit 2**: swapped files (a "cartilage" solid enclosing
    more volume than the bone, or rays that hit only backwards), two identical
    surfaces, and interpenetrating surfaces (more than 20 % of the footprint's rays
    find the cartilage behind the bone). Orientation is checked, not guessed: for
    every connected component of the measured surface, forward misses are re-cast
    backwards; when more rays of a component hit backwards than forwards its normals
    point away from the other surface. With ``normals: as_is`` (default) that is an
    error, ``flip`` reverses all normals, ``auto`` reverses those components and warns.

    The measured mesh gets the vertex field ``thickness`` (mm). The stack keeps its
    order: cartilage, then bone, so with ``from: cartilage`` put ``swap`` before
    ``thickness_stats`` or ``render_map``. (``cartpipe validate`` cannot yet tell
    which of the two meshes carries the field; running on the other one stops with
    "has no vertex field 'thickness'".)
    """
    params = {**SCALE_DEFAULTS, **params}
    _refuse_identical(cartilage, bone)
    if cartilage.edge_report.closed:
        if params["from"] == "bone" and params["method"] == "ray":
            return _solid_thickness(ctx, cartilage, bone, params)
        raise KernelError(
            f"the cartilage {cartilage.label!r} is a closed solid: `from: cartilage` and `method: nearest` need its "
            "articular surface alone (the nearest point of a solid lying on the bone is on its bone side)",
            hint="put `split_solid` before `thickness`, or keep the defaults (rays from the bone)")
    source_name, measured, target = (("bone", bone, cartilage) if params["from"] == "bone"
                                     else ("cartilage", cartilage, bone))
    method, max_mm, normals = params["method"], params["max_mm"], params["normals"]
    if method == "nearest":
        values, _ = nearest_thickness(measured.vertices, target.vertices, target.faces, max_distance=max_mm)
        n_rays, n_misses = measured.n_vertices, int(np.isnan(values).sum())
        ctx.note(method="nearest")
    else:
        values, n_rays, n_misses = _ray_thickness(ctx, source_name, measured, target, params)
    ctx.note(rays=n_rays, misses=n_misses, measured=source_name, max_mm=max_mm)
    if n_rays == 0 or n_misses == n_rays:
        raise KernelError(
            f"no ray from the {source_name} reached the other surface within {max_mm:g} mm",
            hint="check that the two meshes are registered (same frame, same units) or raise max_mm")
    _refuse_coincident(values, cartilage, bone)
    miss_percent = 100.0 * n_misses / n_rays
    measured = measured.with_fields(vertex={"thickness": values}, step=f"thickness ({method} from {source_name})")
    if source_name == "bone":
        return cartilage, measured, miss_percent, n_rays
    return measured, bone, miss_percent, n_rays


def vertices_shared_with(points, other_points) -> np.ndarray:
    """Which points are also, bit for bit, points of ``other_points`` (one sort, no search tree).

    ``split_solid``'s two surfaces share their border vertices exactly, and a file given
    twice shares all of them. Each point's three coordinates are compared as one 24-byte key.

    Examples
    --------
    >>> vertices_shared_with(np.array([[0., 0, 0], [1, 2, 3]]), np.array([[1., 2, 3]])).tolist()
    [False, True]
    """
    def keys(p):
        return np.ascontiguousarray(p, dtype=np.float64).reshape(-1, 3).view(np.dtype((np.void, 24))).ravel()
    return np.isin(keys(points), keys(other_points))


def _refuse_identical(cartilage, bone):
    """Exit 2 when the two inputs are the same surface (the same file given twice, typically)."""
    if not (cartilage.n_vertices and bone.n_vertices) or not (
            0.9 < cartilage.n_vertices / bone.n_vertices < 1.1):
        return  # 90 % of each on the other is impossible with such different vertex counts
    on_bone = vertices_shared_with(cartilage.vertices, bone.vertices).mean()
    if on_bone > IDENTICAL_SHARE and vertices_shared_with(bone.vertices, cartilage.vertices).mean() > IDENTICAL_SHARE:
        raise KernelError(
            f"the cartilage {cartilage.label!r} and the bone {bone.label!r} are the same surface "
            f"({100 * on_bone:.0f} % of the cartilage's vertices are the bone's)",
            hint="give the cartilage and the bone files of the same joint, not one file twice")


def _refuse_coincident(values, cartilage, bone):
    """Exit 2 when the thickness is zero almost everywhere: the two surfaces coincide."""
    valid = values[np.isfinite(values)]
    if len(valid) and np.median(valid) < SELF_CLEARANCE_MM:
        raise KernelError(
            f"the cartilage {cartilage.label!r} lies on the bone {bone.label!r}: the median thickness is "
            f"{np.median(valid):.2g} mm",
            hint="the two inputs are the same surface (or both the bone side): give the articular surface "
                 "as the cartilage")


def _tilt_note(used, raw, rows):
    tilt = tilt_deg(used[rows], raw[rows])
    tilt = tilt[np.isfinite(tilt)]
    if not len(tilt):
        return {}
    median, p95 = np.percentile(tilt, [50, 95])
    return {"median": round(float(median), 2), "p95": round(float(p95), 2), "max": round(float(tilt.max()), 2)}


def _solid_thickness(ctx, solid, bone, params):
    """Thickness of a closed cartilage solid from the bone vertices under its footprint."""
    report = solid.edge_report
    if report.inconsistent_edges:
        raise KernelError(f"cartilage solid {solid.label!r} has {report.inconsistent_edges} edges with "
                          "inconsistent winding, so inside and outside are undefined",
                          hint="re-orient the faces coherently (e.g. MeshLab 'Re-Orient all faces coherently')")
    faces = solid.faces
    volume = enclosed_volume(solid.vertices, faces)
    if volume < 0:
        faces, volume = faces[:, ::-1], -volume
        ctx.note(solid_reoriented=True)
    if bone.edge_report.closed:
        bone_volume = abs(enclosed_volume(bone.vertices, bone.faces))
        if volume >= bone_volume:
            raise KernelError(
                f"the cartilage solid {solid.label!r} encloses {volume:.4g} mm^3, the bone {bone.label!r} only "
                f"{bone_volume:.4g} mm^3: the two inputs look swapped",
                hint="give the cartilage segmentation as `cartilage` and the bone as `bone`")
    repeated = repeated_directed_edges(bone.faces, bone.n_vertices)
    if repeated:
        raise KernelError(f"bone mesh {bone.label!r} has {repeated} edges with inconsistent winding (or "
                          "duplicated faces), so its vertex normals are meaningless there",
                          hint="re-orient the faces coherently (e.g. MeshLab 'Re-Orient all faces coherently') first")
    radius, max_mm = params["normal_radius_mm"], params["max_mm"]
    raw = vertex_normals_at_scale(bone.vertices, bone.faces, 0.0)
    if params["positions"] == "at_scale":
        used, origins = surface_at_scale(bone.vertices, bone.faces, radius)
    else:
        used, origins = vertex_normals_at_scale(bone.vertices, bone.faces, radius), bone.vertices
    if params["normals"] == "flip":
        used = -used
    wall_normals = _articular_face_normals(solid, faces, bone, radius, params["max_gap_mm"])
    result = solid_thickness_along_normals(
        origins, used, solid.vertices, faces, max_gap=params["max_gap_mm"], max_distance=max_mm,
        wall_angle_deg=params["wall_angle_deg"], solid_face_normals=wall_normals,
        bone_vertices=bone.vertices, bone_faces=bone.faces)
    counts = result.counts()
    footprint = result.footprint
    n_rays = int(footprint.sum())
    if n_rays == 0:
        raise KernelError(
            f"no bone vertex of {bone.label!r} lies under the cartilage solid {solid.label!r} (on it, inside it, "
            f"or facing it across at most {params['max_gap_mm']:g} mm)",
            hint="check that the cartilage and bone inputs are not swapped, that they share a frame and units "
                 "(--set units=m for metres), and that the bone's normals point out of it")
    # A thin layer's bone side is about half its surface; the footprint should cover most of that.
    footprint_area = float(vertex_areas(bone.vertices, bone.faces)[footprint].sum())
    _refuse_small_footprint(footprint_area, 0.5 * float(triangle_areas(solid.vertices, faces).sum()), solid, bone)
    depth = result.depth_inside[footprint]
    deep = np.isfinite(depth) & (depth > params["max_gap_mm"])
    if deep.mean() > INTERPENETRATION_SHARE:
        raise KernelError(
            f"the bone {bone.label!r} lies inside the cartilage solid {solid.label!r} by more than "
            f"{params['max_gap_mm']:g} mm at {100 * deep.mean():.0f} % of the footprint: the surfaces "
            "interpenetrate", hint="check the registration of the two files (same segmentation, same frame)")
    n_misses = n_rays - counts["sample"]
    values = result.thickness
    if n_misses == n_rays:
        raise KernelError(f"no ray from the bone under {solid.label!r} left the solid by its articular surface "
                          f"within {max_mm:g} mm ({_category_text(counts)})",
                          hint="raise max_mm or wall_angle_deg, or check the orientation of the bone")
    _refuse_coincident(values, solid, bone)
    face_mask = footprint[bone.faces].all(axis=1)
    with_field = bone.with_fields(vertex={"thickness": values})
    pushed = with_field.submesh(face_mask, step="thickness (ray from the bone under a closed solid)")
    ctx.note(method="ray", measured="bone", solid=True, max_mm=max_mm, rays=n_rays, misses=n_misses,
             rays_by_category={k: v for k, v in counts.items() if v},
             categories={k: CATEGORY_MEANINGS[k] for k, v in counts.items() if v}, normal_radius_mm=radius,
             normal_tilt_deg=_tilt_note(used, raw, footprint), positions=params["positions"],
             bone_inside_solid=int(np.isfinite(depth).sum()),
             footprint_vertices_dropped=int(footprint.sum() - np.unique(bone.faces[face_mask]).size),
             solid_volume_mm3=float(volume))
    return solid, pushed, 100.0 * n_misses / n_rays, n_rays


def _articular_face_normals(solid, faces, bone, radius, max_gap_mm):
    """Face normals of a closed solid for the side-wall test: at scale over its articular side only.

    Diffusing normals over the whole solid would blend the articular and the bone-facing
    normals (opposite directions) where the cartilage thins out at the rim, and make the
    rim look like a wall. The bone-facing faces (split_solid's rule) keep their raw normals.
    """
    facing = bone_facing_faces(solid.vertices, faces, bone.vertices, bone.faces, max_gap=max_gap_mm)
    normals = triangle_normals(solid.vertices, faces)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), np.finfo(float).tiny)
    articular = np.flatnonzero(~facing)
    if len(articular):
        normals[articular] = face_normals_at_scale(solid.vertices, faces[articular], radius)
    return normals


def _refuse_small_footprint(footprint_area, expected_area, cartilage, bone):
    """Exit 2 when the bone lies under only a sliver of the cartilage: the wrong bone, or swapped inputs."""
    if footprint_area < SMALLEST_FOOTPRINT_SHARE * expected_area:
        raise KernelError(
            f"the bone {bone.label!r} lies under only {100 * footprint_area / expected_area:.1f} % of the cartilage "
            f"{cartilage.label!r} ({footprint_area:.3g} of {expected_area:.3g} mm^2): almost every ray misses",
            hint="check that `cartilage` and `bone` are not swapped and that the bone is the one this cartilage "
                 "sits on (same joint, frame and units)")


def _category_text(counts):
    return ", ".join(f"{name.replace('_', ' ')} {count}" for name, count in counts.items() if count)


def _side_wall_hits(values, hit_face, directions, target_face_normals, wall_angle_deg):
    """Rays that meet the target on a face steeper than ``wall_angle_deg`` to the ray.

    A layer's two surfaces are tilted to each other by its thickness gradient only, so the
    ray along the bone normal meets the articular surface nearly head-on; a face seen
    edge-on is the wall of a tissue flap left under d0, or the rim's edge, and the segment
    to it is not the thickness over the vertex. Face normals are taken at the ray's scale.
    """
    hit = np.flatnonzero(np.isfinite(values) & (hit_face >= 0))
    cosine = np.abs(np.einsum("ij,ij->i", target_face_normals[hit_face[hit]], directions[hit]))
    side_wall = np.zeros(len(values), dtype=bool)
    side_wall[hit] = cosine < np.cos(np.radians(wall_angle_deg))
    return side_wall


def _ray_thickness(ctx, source_name, measured, target, params):
    max_mm, normals = params["max_mm"], params["normals"]
    repeated = repeated_directed_edges(measured.faces, measured.n_vertices)
    if repeated:
        raise KernelError(
            f"{source_name} mesh {measured.label!r} has {repeated} edges with inconsistent winding (or "
            "duplicated faces), so its vertex normals are meaningless there",
            hint="re-orient the faces coherently (e.g. MeshLab 'Re-Orient all faces coherently') first")
    radius = params["normal_radius_mm"]
    raw = vertex_normals_at_scale(measured.vertices, measured.faces, 0.0)
    if not np.any(raw):
        raise KernelError(f"{source_name} mesh {measured.label!r} has no vertex with a normal",
                          hint="the mesh has no non-degenerate faces")
    if params["positions"] in ("auto", "at_scale"):
        used, origins = surface_at_scale(measured.vertices, measured.faces, radius)
        target_normals, target_vertices = surface_at_scale(target.vertices, target.faces, radius)
    else:
        used = vertex_normals_at_scale(measured.vertices, measured.faces, radius)
        origins, target_vertices = measured.vertices, target.vertices
        target_normals = vertex_normals_at_scale(target.vertices, target.faces, radius)
    # Bone normals point towards the cartilage; cartilage normals point away from the bone.
    sign = np.full(measured.n_vertices, 1.0 if source_name == "bone" else -1.0)
    if normals == "flip":
        sign = -sign
    casters = {"caster": RayCaster(target_vertices, target.faces),
               "self_caster": RayCaster(origins, measured.faces)}
    args = (origins, measured.faces, target_vertices, target.faces)
    result = normal_ray_thickness(*args, max_distance=max_mm, direction_sign=sign, normals=used, **casters)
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
        result = normal_ray_thickness(*args, max_distance=max_mm, direction_sign=sign, normals=used, **casters)
    values = result.thickness.copy()
    # A ray from a vertex that is also a vertex of the target (where split_solid's two surfaces meet)
    # starts on its own target and would read 0: it is not a thickness.
    starts_on_target = vertices_shared_with(measured.vertices, target.vertices) & result.cast
    values[starts_on_target] = np.nan
    side_wall = _side_wall_hits(values, result.hit_face, sign[:, None] * used,
                                face_normals_at_scale(target_vertices, target.faces, radius, target_normals),
                                params["wall_angle_deg"])
    values[side_wall] = np.nan
    footprint = result.cast & (np.isfinite(result.thickness) | result.occluded | result.hit_behind
                               | starts_on_target)
    n_rays = int(footprint.sum())
    n_misses = int((footprint & np.isnan(values)).sum())
    if source_name == "bone" and n_rays:
        _refuse_small_footprint(float(vertex_areas(measured.vertices, measured.faces)[footprint].sum()),
                                float(triangle_areas(target.vertices, target.faces).sum()), target, measured)
    behind = int((footprint & result.hit_behind).sum())
    if n_rays and behind > INTERPENETRATION_SHARE * n_rays:
        raise KernelError(
            f"at {100 * behind / n_rays:.0f} % of the {source_name} vertices under the other surface the rays meet "
            "it behind the vertex: the cartilage and the bone interpenetrate",
            hint="check the registration of the two scans (same frame, same units), or that the cartilage "
                 "scan is the articular surface and not the bone side")
    counts = {"hits_behind": behind, "occluded": int(result.occluded.sum()),
              "starts_on_cartilage": int(starts_on_target.sum()),
              "side_wall": int(side_wall.sum()),
              "outside_footprint": int((result.cast & ~footprint).sum())}
    ctx.note(method="ray", **counts,
             categories={name: OPEN_SURFACE_CATEGORIES[name] for name, count in counts.items() if count},
             components_reversed=len(inverted), normal_radius_mm=radius,
             normal_tilt_deg=_tilt_note(sign[:, None] * used, sign[:, None] * raw, footprint),
             positions="at_scale" if params["positions"] in ("auto", "at_scale") else "as_is")
    return values, n_rays, n_misses
