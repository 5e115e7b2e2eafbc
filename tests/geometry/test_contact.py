"""Contact sides: orientation of closed solids, the facing side, one side measured against a part of the other."""

import numpy as np
import pytest
import trimesh

from cartpipe.geometry.contact import OpposingSurface, contact_against, facing_side, measure_contact, outward_faces
from cartpipe.geometry.input_error import InputError
from cartpipe.geometry.topology import edge_report
from cartpipe.values import Mesh


def boxes(gap=0.005):
    """A 10 x 10 x 1 mm box under a 20 x 20 x 1 mm box, ``gap`` mm apart (both closed, outward)."""
    low = trimesh.creation.box(extents=(10, 10, 1)).subdivide().subdivide()
    high = trimesh.creation.box(extents=(20, 20, 1)).subdivide().subdivide()
    high.apply_translation((0, 0, 1.0 + gap))
    return low, high


def test_outward_faces_reorients_an_inward_solid_and_refuses_mixed_winding():
    low, _ = boxes()
    faces, reoriented = outward_faces(low.vertices, low.faces[:, ::-1], edge_report(low.faces))
    assert reoriented and np.array_equal(faces, low.faces)
    mixed = low.faces.copy()
    mixed[:3] = mixed[:3, ::-1]
    with pytest.raises(InputError, match="inconsistent winding"):
        outward_faces(low.vertices, mixed, edge_report(mixed), what="surface_a 'x'")


def test_facing_side_of_two_boxes_is_the_pair_of_facing_faces():
    low, high = boxes()
    side = facing_side(low.vertices, low.faces, True, high.vertices, high.faces, behind=1.0, reach=2.0)
    # The facing side is the top of the small box: 100 mm^2.
    assert side.closed and side.facing_area == pytest.approx(100.0, rel=1e-12)
    assert np.all(low.triangles_center[side.mask][:, 2] == pytest.approx(0.5))
    assert facing_side(low.vertices, low.faces, False, high.vertices, high.faces, behind=1.0, reach=2.0).mask.all()
    far = high.vertices + [0, 0, 50.0]
    with pytest.raises(InputError, match="faces the other surface"):
        facing_side(low.vertices, low.faces, True, far, high.faces, behind=1.0, reach=2.0)


def test_an_overlap_looked_for_deeper_than_both_solids_finds_no_far_side():
    # Two 1 mm boxes 0.005 mm apart, eps2 3 mm: the low box's bottom, started 3 mm under (past
    # both boxes), saw the high box's top facing it and was counted (the m4 hip at eps2 3:
    # 1606 mm^2 of contact for 737).
    low, high = boxes()
    side = facing_side(low.vertices, low.faces, True, high.vertices, high.faces, behind=3.0, reach=2.0)
    assert side.facing_area == pytest.approx(100.0, rel=1e-12)
    # A real overlap deeper than the box is still seen: the high box pushed 0.3 mm into the low one.
    pushed = high.vertices - [0, 0, 0.305]
    side = facing_side(low.vertices, low.faces, True, pushed, high.faces, behind=3.0, reach=2.0)
    assert side.facing_area == pytest.approx(100.0, rel=1e-12)


def test_contact_against_a_part_is_measuring_against_that_submesh():
    low, high = boxes()
    mask_low = facing_side(low.vertices, low.faces, True, high.vertices, high.faces, behind=1.0, reach=2.0).mask
    mask_high = facing_side(high.vertices, high.faces, True, low.vertices, low.faces, behind=1.0, reach=2.0).mask
    result = contact_against(low.vertices, low.faces, mask_low, high.vertices, high.faces, mask_high, eps1=0.01,
                             eps2=1.0)
    kept = Mesh(high.vertices, high.faces).submesh(mask_high)
    reference = measure_contact(low.vertices, low.faces, OpposingSurface(kept.vertices, kept.faces), eps1=0.01,
                                eps2=1.0, face_mask_a=mask_low)
    # B's part is the patch of its bottom over A (its border a 5 mm triangle row coarse): A's rim lies past it.
    assert result.region.area == reference.region.area
    assert 80.0 < result.region.area <= 100.0
    assert np.array_equal(result.gap, reference.gap, equal_nan=True)
    far = high.vertices + [100.0, 0, 0]
    with pytest.raises(InputError, match="do not overlap"):
        contact_against(low.vertices, low.faces, mask_low, far, high.faces, mask_high, eps1=0.01, eps2=1.0)


def test_facts_handed_in_give_the_results_computed_without_them():
    # A kernel hands in the mesh's cached face normals, face areas and vertex normals: nothing may change.
    low, high = boxes()
    a, b = Mesh(low.vertices, low.faces), Mesh(high.vertices + [8.0, 0, 0], high.faces)
    patch = b.submesh(b.face_normals[:, 2] < -0.5)  # B's underside, an open surface with a border
    surface = OpposingSurface(patch.vertices, patch.faces)
    plain = measure_contact(a.vertices, a.faces, surface, eps1=0.01, eps2=1.0)
    normals = np.asarray(a.face_normal_vectors).copy()
    vertex_sum = np.zeros((a.n_vertices, 3))
    for k in range(3):
        np.add.at(vertex_sum, a.faces[:, k], normals)
    given = measure_contact(a.vertices, a.faces, surface, eps1=0.01, eps2=1.0, face_normals_a=a.face_normal_vectors,
                            face_areas_a=a.face_areas,
                            vertex_normals_a=vertex_sum / np.linalg.norm(vertex_sum, axis=1, keepdims=True))
    assert plain.region.area > 50.0 and plain.past_border.any()  # A's top under B's shifted border
    assert given.region.area == pytest.approx(plain.region.area, rel=1e-12)
    assert np.allclose(given.gap, plain.gap, rtol=0, atol=1e-12, equal_nan=True)
    exact = measure_contact(a.vertices, a.faces, surface, eps1=0.01, eps2=1.0, face_areas_a=a.face_areas,
                            face_normals_a=a.face_normal_vectors)
    assert exact.region.area == plain.region.area and np.array_equal(exact.gap, plain.gap, equal_nan=True)
    with pytest.raises(ValueError, match="without face_mask_a"):
        measure_contact(a.vertices, a.faces, surface, face_mask_a=np.ones(a.n_faces, dtype=bool),
                        vertex_normals_a=vertex_sum)


def test_border_index_holds_the_border_edges_in_directed_edge_order():
    low, _ = boxes()
    patch = Mesh(low.vertices, low.faces).submesh(low.face_normals[:, 2] > 0.5)
    surface = OpposingSurface(patch.vertices, patch.faces)
    directed = np.concatenate([patch.faces[:, [0, 1]], patch.faces[:, [1, 2]], patch.faces[:, [2, 0]]])
    shared = {tuple(sorted(e)) for e in directed.tolist()}
    count = {e: 0 for e in shared}
    for e in directed.tolist():
        count[tuple(sorted(e))] += 1
    border = directed[[count[tuple(sorted(e))] == 1 for e in directed.tolist()]]
    segments = surface.border_index().faces
    assert len(border) == 16  # the 10 mm square top, subdivided twice: 4 edges of 4 segments
    assert np.array_equal(segments, np.column_stack([border, border[:, 1]]))


@pytest.mark.parametrize("radius", [0.0, 3.0])
def test_facing_side_with_the_mesh_facts_handed_in_is_unchanged(radius):
    from cartpipe.geometry.normals import averaging_operator

    low, high = boxes()
    mesh = Mesh(low.vertices, low.faces)
    plain = facing_side(low.vertices, low.faces, True, high.vertices, high.faces, behind=1.0, reach=2.0,
                        normal_radius_mm=radius)
    given = facing_side(mesh.vertices, mesh.faces, True, high.vertices, high.faces, behind=1.0, reach=2.0,
                        normal_radius_mm=radius, face_areas=mesh.face_areas, face_normals=mesh.face_normal_vectors,
                        operator=averaging_operator(mesh.vertices, mesh.faces, mesh.edge_table[1]))
    assert np.array_equal(given.mask, plain.mask) and given.facing_area == plain.facing_area
    assert given.normal_tilt_deg == plain.normal_tilt_deg
    assert bool(plain.normal_tilt_deg) == (radius > 0)
    # The top (100 mm^2); at 3 mm the normals at scale turn the top rows of the side walls towards B too.
    assert plain.facing_area == pytest.approx(100.0, rel=1e-12) if radius == 0 else 100.0 < plain.facing_area < 110.0


def test_coincident_curved_surfaces_give_the_same_area_however_a_is_triangulated():
    """Two tessellations of one sphere, facing each other: the chord sags (~0.05 mm) exceed eps1.

    With the gap interpolated linearly across A's triangles the area fell with A's resolution
    (1572.7, 1566.3, 1512.1 mm^2 for A split 0, 1 and 2 times: the same geometry); with exact
    gaps inside the triangles where that matters it stays within 0.3 %.
    """
    from scipy.spatial.transform import Rotation

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=25.0)
    a = trimesh.Trimesh(sphere.vertices, sphere.faces[sphere.vertices[sphere.faces].mean(axis=1)[:, 2] > 15])
    other = trimesh.creation.icosphere(subdivisions=4, radius=25.0)
    other.vertices = Rotation.from_euler("xyz", [7, 11, 13], degrees=True).apply(other.vertices)
    b = other.faces[other.vertices[other.faces].mean(axis=1)[:, 2] > 10][:, ::-1]  # the cup, facing A
    surface = OpposingSurface(other.vertices, b)
    areas = [measure_contact(m.vertices, m.faces, surface).region for m in (a, a.subdivide(), a.subdivide().subdivide())]
    assert areas[0].split_faces > 0
    assert max(r.area for r in areas) - min(r.area for r in areas) < 0.003 * areas[0].area
    assert areas[0].area < 0.95 * a.area  # the chords of A dip away from B between its vertices


def test_nearly_parallel_surfaces_give_the_same_area_however_a_is_triangulated():
    """Two nearly concentric spheres 0.05-0.25 mm apart, eps1 0.2 mm: the chord sags (~0.01 mm) are
    far below eps1, but the gap changes by only ~0.005 mm across a triangle of A, so the iso-line
    gap = eps1 moves by a whole triangle for an error of that size.

    With a split tolerance of 3 % of eps1 alone, A split 0, 1 and 2 times (the same geometry) gave
    853.9, 853.9 and 825.4 mm^2 (libhip m3 with gap at eps1 0.2: 379.7, 377.4, 374.4 mm^2 on A's
    side, 363.2 on B's); the tolerance also follows each triangle's own gap range.
    """
    from scipy.spatial.transform import Rotation

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=25.0)
    a = trimesh.Trimesh(sphere.vertices, sphere.faces[sphere.vertices[sphere.faces].mean(axis=1)[:, 2] > 12])
    other = trimesh.creation.icosphere(subdivisions=5, radius=25.05)
    other.vertices = Rotation.from_euler("xyz", [7, 11, 13], degrees=True).apply(other.vertices) + [0, 0, 0.2]
    surface = OpposingSurface(other.vertices, other.faces[other.vertices[other.faces].mean(axis=1)[:, 2] > 8][:, ::-1])
    areas = [measure_contact(m.vertices, m.faces, surface, eps1=0.2).region.area
             for m in (a, a.subdivide(), a.subdivide().subdivide())]
    assert max(areas) - min(areas) < 0.002 * areas[-1]
    # The gap is below 0.2 mm where cos(theta) < 0.7518 on A: a band from the cap's rim (cos 0.48).
    assert 0.3 * a.area < areas[0] < 0.6 * a.area


def test_the_sub_triangles_are_capped_per_level(monkeypatch):
    # A large coarse pair of coincident surfaces could ask for 256 sub-triangles per face: each
    # level is split only while it stays under MAX_SUB_TRIANGLES.
    from scipy.spatial.transform import Rotation

    from cartpipe.geometry.contact import refine

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=25.0)
    a = trimesh.Trimesh(sphere.vertices, sphere.faces[sphere.vertices[sphere.faces].mean(axis=1)[:, 2] > 15])
    other = trimesh.creation.icosphere(subdivisions=4, radius=25.0)
    other.vertices = Rotation.from_euler("xyz", [7, 11, 13], degrees=True).apply(other.vertices)
    surface = OpposingSurface(other.vertices, other.faces[other.vertices[other.faces].mean(axis=1)[:, 2] > 10][:, ::-1])
    full = measure_contact(a.vertices, a.faces, surface).region
    monkeypatch.setattr(refine, "MAX_SUB_TRIANGLES", 4 * 200)
    capped = measure_contact(a.vertices, a.faces, surface).region
    # Past the bound the faces keep their linear gaps (the area of A's triangulation), and say so.
    assert capped.split_capped and not full.split_capped
    assert capped.split_faces < full.split_faces and np.isfinite(capped.area)


def test_a_face_as_deep_inside_the_other_solid_as_the_rays_back_off_faces_it_whatever_the_pose():
    # The m7 hip had a face 1.00015e-3 mm inside the acetabular cartilage: the inside test's forward
    # ray, started 1e-3 mm behind the face, began 1.5e-7 mm in front of the other solid's face, so
    # float32 rounding chose whether it left the solid; a 1-degree rotation moved the area 6.4e-4.
    from scipy.spatial.transform import Rotation

    from cartpipe.geometry.facing import facing_faces

    for depth in (1.00001e-3, 2.00001e-3, 0.3):
        low, high = boxes(gap=-depth)
        areas = set()
        for seed in range(12):
            turn = Rotation.from_rotvec(np.random.default_rng(seed).normal(size=3) * np.radians(1)).as_matrix()
            a, b = (box.vertices @ turn.T + [300.0, -200.0, 800.0] for box in (low, high))
            mask = facing_faces(a, low.faces, b, high.faces, behind=1.0, max_gap=2.0, within_other=True)
            areas.add(round(float(low.area_faces[mask].sum()), 9))
        assert areas == {100.0}, (depth, areas)
