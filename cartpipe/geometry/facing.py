"""Which faces of a surface face another surface: across a small gap, along their own normals."""

from __future__ import annotations

import numpy as np

from cartpipe.geometry.areas import triangle_normals
from cartpipe.geometry.normals import face_normals_at_scale
from cartpipe.geometry.raycast import ORIGIN_BACKOFF_MM, RayCaster

#: Largest angle between a face's own normal and its normal at scale still taken as noise (see
#: :func:`facing_faces`); scanner noise at 0.02 mm and 0.3 mm spacing tilts faces by a median ~5 degrees.
FACING_NOISE_TILT_DEG = 30.0
#: Surfaces closer than this are taken to coincide: a face this little behind the other surface is on it.
#: Twice the rays' back-off (:data:`cartpipe.geometry.raycast.ORIGIN_BACKOFF_MM`): the forward ray of the
#: inside test starts that far behind the face, so a face less deep than the back-off saw the other
#: surface's face behind it as the way out, and one as deep as it was decided by float32 rounding (a face
#: of the m7 hip 1.00015e-3 mm inside the acetabular cartilage: kept or dropped by a 1-degree rotation).
COINCIDENT_MM = 2 * ORIGIN_BACKOFF_MM


def facing_faces(vertices, faces, other_vertices, other_faces, *, behind, max_gap, caster=None,
                 normal_radius_mm=0.0, face_normals=None, normals_at_scale=None, within_other=False) -> np.ndarray:
    """Faces of a closed solid that face the other surface: its articular side towards it.

    A face faces the other surface when the ray along its outward normal, started
    ``behind`` under its centroid (so that an overlap up to that depth is seen),
    first meets the other surface within ``behind + max_gap`` on a face whose normal
    opposes its own. The opposition test rejects the far side of a thin solid and a
    ray that starts inside the other solid and leaves it.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        Closed solid, normals pointing out of it.
    other_vertices : (p, 3) float ndarray
    other_faces : (q, 3) int ndarray
        The opposing surface, normals pointing out of its solid (towards this one).
    behind : float
        Largest overlap depth to look through (eps2).
    max_gap : float
        Largest gap across which a face still faces the other surface.
    caster : RayCaster, optional
        Prebuilt caster for the other surface.
    normal_radius_mm : float
        The rays follow the face normals at this scale
        (:func:`cartpipe.geometry.normals.face_normals_at_scale`), so scanner noise does not
        tilt them, wherever the two are within :data:`FACING_NOISE_TILT_DEG` (beyond that the
        face is on a feature edge and keeps its own); 0 (default) uses each face's own normal.
    within_other : bool
        A face that meets the other surface behind itself (an overlap) must lie inside the other
        solid: the ray forwards from its centroid leaves it (meets it first on a face whose normal
        points along the ray). Without it a ``behind`` larger than both solids' thickness lets
        the far (bone) side of one see the far side of the other through both (the m4 hip at
        eps2 3 mm: 1606 mm^2 of contact for 737).

    Returns
    -------
    (m,) bool ndarray

    Examples
    --------
    Two unit cubes 0.5 mm apart along z: only the two triangles of the lower cube's top face face the upper one.

    >>> import trimesh
    >>> low, high = trimesh.creation.box(), trimesh.creation.box()
    >>> _ = high.apply_translation((0, 0, 1.5))
    >>> int(facing_faces(low.vertices, low.faces, high.vertices, high.faces, behind=1.0, max_gap=1.0).sum())
    2
    """
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    normal = triangle_normals(vertices, faces) if face_normals is None else face_normals
    length = np.linalg.norm(normal, axis=1)
    usable = np.flatnonzero(length > 0)
    unit = normal[usable] / length[usable, None]
    if normal_radius_mm > 0:
        # The normal at scale replaces a face's own where the two differ by noise, not where they
        # differ by a feature: near a sharp edge of the solid (its rim wall) the normal at scale
        # blends the two sides and would make the wall face the other surface.
        if normals_at_scale is None:
            normals_at_scale = face_normals_at_scale(vertices, faces, normal_radius_mm)
        at_scale = normals_at_scale[usable]
        noise_tilt = np.einsum("ij,ij->i", at_scale, unit) > np.cos(np.radians(FACING_NOISE_TILT_DEG))
        unit[noise_tilt] = at_scale[noise_tilt]
    centroid = (a[usable] + b[usable] + c[usable]) / 3.0
    caster = caster or RayCaster(other_vertices, other_faces)
    along, hit = caster.first_hit(centroid - behind * unit, unit, max_distance=behind + max_gap)
    hit_rows = np.flatnonzero(hit >= 0)
    opposed = np.einsum("ij,ij->i", triangle_normals(other_vertices, other_faces[hit[hit_rows]]), unit[hit_rows]) < 0
    if within_other:
        # Met behind the face (beyond the rounding of coincident surfaces): an overlap only if
        # the face lies inside the other solid.
        overlap = hit_rows[opposed & (along[hit_rows] < behind - COINCIDENT_MM)]
        _, ahead = caster.first_hit(centroid[overlap], unit[overlap], max_distance=behind + max_gap)
        inside = ahead >= 0
        inside[inside] = np.einsum("ij,ij->i", triangle_normals(other_vertices, other_faces[ahead[inside]]),
                                   unit[overlap[inside]]) > 0
        keep = np.ones(len(usable), dtype=bool)
        keep[overlap[~inside]] = False
        opposed &= keep[hit_rows]
    facing = np.zeros(len(faces), dtype=bool)
    facing[usable[hit_rows[opposed]]] = True
    return facing


def bone_facing_faces(vertices, faces, bone_vertices, bone_faces, *, tolerance=0.1, max_gap=0.5,
                      caster=None) -> np.ndarray:
    """Which faces of a closed, outward-oriented solid lie on or face a bone surface.

    A face is bone-facing when the ray from its centroid along its outward normal,
    started ``tolerance`` behind the face (inside the solid), first crosses the bone
    within ``2 tolerance + max_gap`` on a bone face whose outward normal opposes its
    own (:func:`facing_faces`, the same test contact areas use). That
    accepts faces lying on the bone within ``tolerance`` whatever their small tilt
    (coincident, differently triangulated surfaces), and faces separated from the
    bone by a gap of up to ``max_gap`` that look straight at it. Articular faces look
    away from the bone; the side wall at the cartilage rim looks along it and is
    articular unless the bone rises in front of it within the gap.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        Closed solid, normals pointing out of it.
    bone_vertices : (p, 3) float ndarray
    bone_faces : (q, 3) int ndarray
        Bone surface, normals pointing out of the bone.
    tolerance : float
        How far off the bone a face may lie, in any direction.
    max_gap : float
        How far beyond that a face may be from the bone straight ahead of it.
    caster : RayCaster, optional
        Prebuilt caster for the bone.

    Returns
    -------
    (m,) bool ndarray

    Examples
    --------
    A cube standing on a bone plane z = 0 (normal +z): only its two bottom triangles face the bone.

    >>> import trimesh
    >>> cube = trimesh.creation.box(extents=(1, 1, 1)); _ = cube.apply_translation((0, 0, 0.5))
    >>> plane_v = np.array([[-5., -5, 0], [5, -5, 0], [5, 5, 0], [-5, 5, 0]])
    >>> plane_f = np.array([[0, 1, 2], [0, 2, 3]])
    >>> int(bone_facing_faces(cube.vertices, cube.faces, plane_v, plane_f).sum())
    2
    """
    return facing_faces(np.asarray(vertices, dtype=np.float64), faces, bone_vertices, bone_faces,
                        behind=tolerance, max_gap=tolerance + max_gap, caster=caster)


