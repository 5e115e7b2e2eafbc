"""Which part of each surface takes part in a contact measurement, and one side measured against the other."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.closest_point import TriangleMeshIndex
from cartpipe.geometry.contact.measure import ContactResult, measure_contact
from cartpipe.geometry.contact.surface import OpposingSurface
from cartpipe.geometry.enclosed_volume import enclosed_volume
from cartpipe.geometry.facing import facing_faces
from cartpipe.geometry.input_error import InputError
from cartpipe.geometry.normals import averaging_operator, face_normals_at_scale, tilt_summary, vertex_normals_at_scale
from cartpipe.geometry.raycast import RayCaster


def outward_faces(vertices, faces, report, *, what="surface", volume=None):
    """Faces wound so that the normals point out of a closed solid (an open scan's as given).

    The side a point overlaps from is read off the normals, so they must be consistent.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
    report : cartpipe.geometry.topology.EdgeReport
        The edge report of ``faces`` (``mesh.edge_report``).
    what : str
        The surface's name in messages.
    volume : float, optional
        :func:`cartpipe.geometry.enclosed_volume.enclosed_volume` of a closed ``faces``, when the
        caller has it.

    Returns
    -------
    faces : (m, 3) int ndarray
    reoriented : bool
        A closed solid wound inwards had its faces reversed.

    Examples
    --------
    >>> import trimesh
    >>> from cartpipe.geometry.topology import edge_report
    >>> box = trimesh.creation.box()
    >>> faces, reoriented = outward_faces(box.vertices, box.faces[:, ::-1], edge_report(box.faces))
    >>> reoriented, bool((faces == box.faces).all())
    (True, True)
    """
    if report.inconsistent_edges:
        raise InputError(
            f"{what} has {report.inconsistent_edges} edges with inconsistent winding: "
            "the side of a gap (overlap or not) is read off the normals",
            hint="add a `repair` step after its `load` (it orients the faces consistently)")
    if report.closed and (enclosed_volume(vertices, faces) if volume is None else volume) < 0:
        return faces[:, ::-1], True  # a closed mesh has no border edges to re-index
    return faces, False


#: How deep inside the other solid a closed solid's faces are looked for, to tell a wrong pose (mm).
DEEP_LOOK_MM = 10.0


@dataclass(frozen=True)
class FacingSide:
    """The faces of one surface that take part: all of an open scan, the facing side of a closed solid.

    Attributes
    ----------
    mask : (m,) bool ndarray
    closed : bool
    facing_area : float
        Area of the faces in ``mask`` (mm^2; closed solids only, else NaN).
    normal_tilt_deg : dict
        :func:`cartpipe.geometry.normals.tilt_summary` of the facing rule's normals at scale
        against the faces' own (closed solids with ``normal_radius_mm`` > 0, else empty).
    deep_area : float
        Area of the faces that lie inside the other solid deeper than ``behind`` (looked for down
        to :data:`DEEP_LOOK_MM`): not measured (an overlap beyond eps2), but a sign of a wrong pose.
    """

    mask: np.ndarray
    closed: bool
    facing_area: float
    normal_tilt_deg: dict
    deep_area: float = 0.0


def facing_side(vertices, faces, closed, other_vertices, other_faces, *, behind, reach, normal_radius_mm=0.0,
                face_areas=None, face_normals=None, operator=None, what="surface") -> FacingSide:
    """The part of a surface measured for contact: a closed solid's side facing the other surface.

    A face of a closed solid takes part when :func:`cartpipe.geometry.facing.facing_faces`
    says it faces the other surface: the ray along its outward normal, started ``behind``
    under it, first meets the other surface within ``behind + reach`` on a face whose normal
    opposes it. That keeps the articular side and drops the bone side and the far side of a
    thin solid. Open scans take part whole.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
    faces : (m, 3) int ndarray
        Outward wound (:func:`outward_faces`).
    closed : bool
    other_vertices, other_faces : ndarray
        The other surface, outward wound.
    behind, reach : float
        Largest overlap looked through (eps2) and largest gap across which a face faces (mm).
    normal_radius_mm : float
        The facing rule's normals at this scale (0: each face's own).
    face_areas : (m,) float ndarray, optional
        Areas of ``faces``.
    face_normals : (m, 3) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_normals` of ``faces``, when the caller has them.
    operator : cartpipe.geometry.normals.AveragingOperator, optional
        The mesh's :func:`cartpipe.geometry.normals.averaging_operator`, when the caller keeps one.
    what : str
        The surface's name in messages.

    Returns
    -------
    FacingSide
    """
    if not closed:
        return FacingSide(np.ones(len(faces), dtype=bool), False, float("nan"), {})
    # The normals at scale serve the facing rule and its tilt report: computed once, from one operator.
    at_scale = None
    if normal_radius_mm > 0:
        operator = operator or averaging_operator(vertices, faces)
        at_scale = face_normals_at_scale(vertices, faces, normal_radius_mm, vertex_normals=vertex_normals_at_scale(
            vertices, faces, normal_radius_mm, operator=operator, face_normals=face_normals))
    caster = RayCaster(other_vertices, other_faces)  # one scene for the facing side and the deep look
    mask = facing_faces(vertices, faces, other_vertices, other_faces, behind=behind, max_gap=reach, caster=caster,
                        normal_radius_mm=normal_radius_mm, face_normals=face_normals, normals_at_scale=at_scale,
                        within_other=True)
    if not mask.any():
        raise InputError(
            f"no face of the closed {what} faces the other surface within {reach:g} mm (or overlaps it by up to "
            f"{behind:g} mm)",
            hint="check that both surfaces are in the loaded pose (transform) and in mm, or raise facing_gap_mm")
    area = triangle_areas(vertices, faces) if face_areas is None else face_areas
    deep_area = 0.0
    if behind < DEEP_LOOK_MM:
        deep = np.flatnonzero(facing_faces(vertices, faces, other_vertices, other_faces, behind=DEEP_LOOK_MM,
                                           max_gap=0.0, caster=caster, normal_radius_mm=normal_radius_mm,
                                           face_normals=face_normals, normals_at_scale=at_scale,
                                           within_other=True) & ~mask)
        if len(deep):
            # Inside the other solid, but how deep: the distance to its surface, not along the normal
            # (a side wall grazing into it meets its surface far behind along its own normal).
            centroid = vertices[faces[deep]].mean(axis=1)
            depth = TriangleMeshIndex(other_vertices, other_faces).exact(centroid, with_nearest_vertex=False).distance
            deep_area = float(area[deep[depth > behind]].sum())
    tilt = {}
    if normal_radius_mm > 0:
        at_zero = face_normals_at_scale(vertices, faces, 0.0, vertex_normals=vertex_normals_at_scale(
            vertices, faces, 0.0, face_normals=face_normals))
        tilt = tilt_summary(at_scale, at_zero)
    return FacingSide(mask, True, float(area[mask].sum()), tilt, deep_area)


def contact_against(vertices, faces, mask, other_vertices, other_faces, other_mask, *, eps1, eps2, method="clip",
                    other_edges=None, face_normals=None, face_areas=None, vertex_normals=None,
                    names=("surface_a", "surface_b")) -> ContactResult:
    """Contact of the part ``mask`` of one surface against the part ``other_mask`` of the other.

    Parameters
    ----------
    vertices, faces : ndarray
        The measured surface (A), outward wound; ``mask`` its faces taking part.
    other_vertices, other_faces : ndarray
        The other surface (B), outward wound; ``other_mask`` its faces taking part (their
        border is B's border).
    eps1, eps2 : float
    method : {"clip", "triangle"}
    other_edges : cartpipe.geometry.topology.EdgeReport, optional
        Edge report of ``other_faces``, used when all of B takes part.
    face_normals : (m, 3) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_normals` of ``faces``.
    face_areas : (m,) float ndarray, optional
        :func:`cartpipe.geometry.areas.triangle_areas` of ``faces``.
    vertex_normals : (n, 3) float ndarray, optional
        :func:`cartpipe.geometry.vertex_geometry.vertex_normals` of ``faces``; used when all of
        the surface takes part.
    names : (str, str)
        The two surfaces' names in messages.

    Returns
    -------
    ContactResult

    Raises
    ------
    InputError
        No point of A lies over B (inside its border).
    """
    if other_mask.all():
        opposite = OpposingSurface(other_vertices, other_faces, other_edges)
    else:
        kept = np.asarray(other_faces)[other_mask]
        used = np.zeros(len(other_vertices), dtype=bool)
        used[kept.ravel()] = True
        new_index = np.cumsum(used) - 1
        opposite = OpposingSurface(np.asarray(other_vertices)[used], new_index[kept])
    whole = mask.all()
    result = measure_contact(vertices, faces, opposite, eps1=eps1, eps2=eps2, method=method,
                             face_mask_a=None if whole else mask, face_normals_a=face_normals, face_areas_a=face_areas,
                             vertex_normals_a=vertex_normals if whole else None)
    if not np.isfinite(result.gap).any():
        raise InputError(
            f"{names[0]} and {names[1]} do not overlap: no point of one lies over the other "
            "(inside its border), so there is no gap to measure",
            hint="check that both surfaces are in the same frame, units and loaded pose (transform_a/transform_b)")
    refuse_same_surface(result, names)
    return result


#: Gaps under this (mm) at most of A's vertices, with B's normals pointing the same way, make A a copy of B.
SAME_SURFACE_GAP_MM = 1e-3
#: ... at more than this share of A's vertices.
SAME_SURFACE_SHARE = 0.5


def refuse_same_surface(result: ContactResult, names=("surface_a", "surface_b")):
    """InputError when A lies on B with the same orientation: one surface given twice, not two in contact.

    Two cartilage surfaces in contact face each other: their normals are opposed where they
    touch. A file given twice, or a B whose file holds A's surface too (a combined export of
    the joint's cartilages), lies on A within rounding with its normals pointing the same way,
    and would read as contact everywhere. Refused when more than :data:`SAME_SURFACE_SHARE` of
    A's vertices are within :data:`SAME_SURFACE_GAP_MM` of B and most of the normals near B
    are not opposed (``result.opposed_fraction < 0.5``); the share is of the vertices over B on
    A's classified faces (a closed solid's side facing B).

    Examples
    --------
    >>> r = ContactResult(None, np.zeros(4), np.ones(4, bool), np.zeros(4, bool), 0.0, 0.0, 0, {})
    >>> refuse_same_surface(r)
    Traceback (most recent call last):
    ...
    cartpipe.geometry.input_error.InputError: surface_a lies on surface_b with the same orientation: 100 % of its vertices over it are within 0.001 mm of it and 100 % of the normals there point the same way; that is one surface given twice, not two surfaces in contact
    """
    measured = np.isfinite(result.gap)  # over B, on A's classified faces (a closed solid's facing side)
    share = float(np.mean(np.abs(result.gap[measured]) < SAME_SURFACE_GAP_MM)) if measured.any() else 0.0
    if share > SAME_SURFACE_SHARE and result.opposed_fraction < 0.5:
        raise InputError(
            f"{names[0]} lies on {names[1]} with the same orientation: {100 * share:.0f} % of its vertices over it are "
            f"within {SAME_SURFACE_GAP_MM:g} mm of it and {100 * (1 - result.opposed_fraction):.0f} % of the normals "
            "there point the same way; that is one surface given twice, not two surfaces in contact",
            hint="give the two opposing cartilage surfaces (e.g. femoral and acetabular), each in its own file; "
                 "if one file holds both (a combined export), split it first, or keep only its largest part "
                 "(cartpipe pipelines copy contact mine.yaml, then largest_component after its load)")
