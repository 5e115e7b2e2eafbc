"""Contact area (Grabner et al. 2007, 3.8, Fig. 9): clipping, the three steps, synth truth, the hip."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from cartpipe.apps.cli import main
from cartpipe.errors import KernelError
from cartpipe.meshio import read_mesh
from cartpipe.apps.synth import SpecimenParams, generate_specimen, load_truth
from cartpipe.values import Mesh
from cartpipe.geometry.contact.clip import ConvexPolygons
from cartpipe.geometry.topology import boundary_edge_mask, directed_edges, edge_report
from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.boundary import edge_connected_face_labels
from cartpipe.geometry.contact import OpposingSurface, contact_region, measure_contact
from cartpipe.kernels.contact import contact
from cartpipe.geometry.facing import facing_faces
from cartpipe.kernels.denoise import denoise
from tests.conftest import REPO

PIPELINE = REPO / "pipelines" / "contact.yaml"
EPS1, EPS2 = 0.01, 1.0
# Quadrature rays of the synth truth: relative error ~4e-7, four times faster than the default.
TRUTH_RESOLUTION = 4096


def rect_patch(x0, x1, y0, y1, nx, ny, height=lambda x, y: 0.0 * x, facing_down=False, label="patch"):
    """A structured rectangular patch z = height(x, y); normals +z, or -z when ``facing_down``."""
    x, y = np.meshgrid(np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1), indexing="ij")
    vertices = np.column_stack([x.ravel(), y.ravel(), height(x, y).ravel()])
    idx = np.arange((nx + 1) * (ny + 1)).reshape(nx + 1, ny + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return Mesh.from_arrays(vertices, faces[:, ::-1] if facing_down else faces, label=label)


def surface_a(n=20):
    """A: the 10 x 10 mm square at z = 0, normals +z (towards B)."""
    return rect_patch(0, 10, 0, 10, n, n, label="surface_a")


def plane_b(height, x1=12.0, nx=23):
    """B: a patch over [-2, x1] x [-2, 12] at z = height(x, y), normals -z (towards A), another grid than A's."""
    return rect_patch(-2, x1, -2, 12, nx, 19, height, facing_down=True, label="surface_b")


def run(ctx, a, b, **params):
    defaults = {p.name: p.default for p in contact.kernel_spec.params}
    pushed = contact(ctx, a, b, **{**defaults, **params})
    names = [o.name for o in contact.kernel_spec.pushes]
    return dict(zip(names, pushed))


def measure(a, b, **kwargs):
    return measure_contact(a.vertices, a.faces, OpposingSurface(b.vertices, b.faces), **kwargs)


# Clipping ----------------------------------------------------------------------------


def test_clipping_splits_a_triangle_into_parts_that_add_up():
    rng = np.random.default_rng(3)
    corners = rng.normal(size=(500, 3, 3))
    values = rng.normal(size=(500, 3, 1))
    polygons = ConvexPolygons.from_triangles(corners, values)
    kept, rest = polygons.clip(polygons.feature(3)), polygons.clip(-polygons.feature(3))
    area = triangle_areas(corners.reshape(-1, 3), np.arange(1500).reshape(-1, 3))
    assert np.allclose(kept.areas() + rest.areas(), area, rtol=1e-10, atol=1e-12)
    assert np.all(kept.max_feature(3)[kept.count > 0] >= 0)
    # A linear feature integrates to area x mean of the corners over the whole triangle.
    assert np.allclose(kept.integrals(3) + rest.integrals(3), area * values[:, :, 0].mean(axis=1), atol=1e-10)


def test_clipping_a_strip_between_two_iso_lines_is_exact():
    corners = np.array([[[0.0, 0, 0], [4, 0, 0], [0, 4, 0]]])
    polygons = ConvexPolygons.from_triangles(corners)
    right = polygons.clip(polygons.feature(0) - 1.0)
    strip = right.clip(3.0 - right.feature(0))
    # 1 <= x <= 3 under the hypotenuse x + y = 4: trapezoid with heights 3 and 1.
    assert strip.areas()[0] == pytest.approx(4.0, rel=1e-12)
    # Its centroid: the integral of x (4 - x) over [1, 3] is 22/3, divided by the area 4.
    assert strip.integrals(0)[0] / strip.areas()[0] == pytest.approx(11 / 6, rel=1e-12)


# Fig. 9, step by step, on hand-built geometry ------------------------------------------


@pytest.mark.parametrize("height, expected", [
    (EPS1 * 1.001, 0.0),      # a gap just above eps1 is out
    (EPS1 * 0.999, 100.0),    # a gap just below eps1 is in
    (-EPS2 * 0.999, 100.0),   # an overlap just below eps2 is in
    (-EPS2 * 1.001, 0.0),     # an overlap just beyond eps2 is out
])
def test_step1_eps1_and_eps2_bound_the_contact(ctx, height, expected):
    out = run(ctx, surface_a(), plane_b(lambda x, y: height + 0 * x))
    assert out["contact_area"] == pytest.approx(expected, abs=1e-9)
    a = out["surface_a"]
    assert (a.vertex_fields["in_contact"] == (expected > 0)).all()
    assert np.allclose(a.vertex_fields["gap"], height, atol=1e-12)
    if expected:
        assert out["contact_fraction"] == pytest.approx(100.0)
        assert out["max_overlap"] == pytest.approx(max(-height, 0.0)) == pytest.approx(out["mean_overlap"])
    if height < -EPS2:
        assert any("overlap the other surface by eps2" in w for w in ctx.warnings)


def test_step2_the_side_is_read_off_a_normal_unless_a_lies_in_front_of_b(ctx):
    b = plane_b(lambda x, y: 0.5 + 0 * x)  # 0.5 mm ahead of A along +z: a gap, not in contact
    assert run(ctx, surface_a(), b)["contact_area"] == 0.0
    # B 0.3 mm behind A, its normal still towards -z: A lies inside B's body (above B), an overlap.
    out = run(ctx, surface_a(), plane_b(lambda x, y: -0.3 + 0 * x))
    assert np.allclose(out["surface_a"].vertex_fields["gap"], -0.3) and out["contact_area"] == pytest.approx(100.0)
    flipped = surface_a()
    flipped = Mesh.from_arrays(flipped.vertices, flipped.faces[:, ::-1], label="surface_a")
    # A's normal now points away, so B lies behind it along A's normal; but A lies in front of B's
    # face (outside B): no overlap (the paper's step 2 alone read 0.5 mm of it, 100 mm^2 of contact).
    result = measure(flipped, b, eps1=EPS1, eps2=EPS2)
    assert np.allclose(result.gap, 0.5) and not result.in_contact.any() and result.opposed_fraction == 0.0
    # The kernel stops there: with one surface inside out, its overlaps would read as gaps.
    with pytest.raises(KernelError, match="100 % of its normals point the same way as 'surface_b'"):
        run(ctx, flipped, b)


def test_one_open_scan_inside_out_stops_instead_of_reading_overlaps_as_gaps(tmp_path):
    """The synthetic pair with A (or B) inside out measured 13.7 (13.1) mm^2 instead of 257.0, exit 0: 0 % opposed."""
    specimen = REPO / "data" / "synthetic" / "contact"
    for name in ("surface_a", "surface_b"):
        vertices, faces = read_mesh(specimen / f"{name}.ply")
        trimesh.Trimesh(vertices, faces[:, ::-1], process=False).export(tmp_path / f"{name}_inverted.ply")
    for a, b in ((tmp_path / "surface_a_inverted.ply", specimen / "surface_b.ply"),
                 (specimen / "surface_a.ply", tmp_path / "surface_b_inverted.ply")):
        code = main(["run", str(PIPELINE), str(a), str(b), "--out", str(tmp_path / "out"), "--quiet"])
        assert code == 2
        assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_step3_a_region_past_b_border_is_out_with_the_border_cut_inside_triangles(ctx):
    # B ends at x = 5.3, which is no grid line of A (0.5 mm spacing): the border cuts triangles.
    out = run(ctx, surface_a(), plane_b(lambda x, y: 0.005 + 0 * x, x1=5.3, nx=11))
    assert out["contact_area"] == pytest.approx(53.0, rel=1e-9)
    a = out["surface_a"]
    past = a.vertices[:, 0] > 5.3
    assert not a.vertex_fields["in_contact"][past].any() and np.isnan(a.vertex_fields["gap"][past]).all()
    assert a.vertex_fields["in_contact"][~past].all()
    assert out["contact_centroid_x"] == pytest.approx(2.65, rel=1e-9)
    assert ctx.report["surface_a_vertices_past_border"] == past.sum()


def test_per_triangle_rule_counts_the_cut_triangles_whole(ctx):
    out = run(ctx, surface_a(), plane_b(lambda x, y: 0.005 + 0 * x, x1=5.3, nx=11), method="triangle")
    # Triangles with a corner at x <= 5.3 (columns up to x = 5.5) count whole: 5.5 x 10.
    assert out["contact_area"] == pytest.approx(55.0, rel=1e-9)


def test_clipping_is_exact_for_a_linear_gap():
    # B crosses A along x = 3 with slope 0.1: gap (0.3 - 0.1 x) / sqrt(1.01) on A.
    a, b = surface_a(), plane_b(lambda x, y: 0.3 - 0.1 * x)
    eps1, eps2 = 0.01, 0.5
    region = measure(a, b, eps1=eps1, eps2=eps2).region
    scale = np.sqrt(1.01)
    low, high = 3.0 - 10 * eps1 * scale, 3.0 + 10 * eps2 * scale
    assert region.area == pytest.approx(10 * (high - low), rel=1e-9)
    assert region.centroid == pytest.approx([(low + high) / 2, 5.0, 0.0], abs=1e-9)
    assert region.max_overlap == pytest.approx(eps2, rel=1e-9)
    overlap_integral = 10 * 0.1 / scale * (high - 3.0) ** 2 / 2
    assert region.mean_overlap == pytest.approx(overlap_integral / region.area, rel=1e-9)


def test_contact_region_keeps_only_the_masked_faces():
    a = surface_a()
    mask = a.vertices[a.faces].mean(axis=1)[:, 0] < 5.0
    region = contact_region(a.vertices, a.faces, np.zeros(a.n_vertices), eps1=EPS1, eps2=EPS2, face_mask=mask)
    assert region.area == pytest.approx(50.0) and region.full_faces == mask.sum()


# Closed solids: the facing rule --------------------------------------------------------


def box(extents, center, max_edge=0.5, label="box"):
    tm = trimesh.creation.box(extents=extents)
    vertices, faces = trimesh.remesh.subdivide_to_size(tm.vertices, tm.faces, max_edge=max_edge)
    tm = trimesh.Trimesh(vertices + center, faces)  # merges the subdivision's duplicate vertices
    return Mesh.from_arrays(tm.vertices, tm.faces, label=label)


def slab(bottom, thickness, half_size=8.0, n=40, label="surface_b"):
    """Closed solid between z = bottom(x, y) and bottom + thickness over a square, with side walls."""
    lower = rect_patch(-half_size, half_size, -half_size, half_size, n, n, bottom, facing_down=True)
    upper = rect_patch(-half_size, half_size, -half_size, half_size, n, n, lambda x, y: bottom(x, y) + thickness)
    k = lower.n_vertices
    # Walls along the upper patch's border: its border edges a -> b run anticlockwise seen from above.
    rim = directed_edges(upper.faces)[boundary_edge_mask(upper.faces)] + k
    a, b = rim[:, 0], rim[:, 1]
    wall = np.concatenate([np.column_stack([b, a, a - k]), np.column_stack([b, a - k, b - k])])
    faces = np.concatenate([lower.faces, upper.faces + k, wall])
    solid = Mesh.from_arrays(np.vstack([lower.vertices, upper.vertices]), faces, label=label)
    assert edge_report(solid.faces).is_closed_oriented_manifold and solid.to_trimesh().volume > 0
    return solid


def overlapped_thin_slab():
    """A box A (top z = 0) pressed 0.3 mm into a 0.5 mm slab B whose underside is z = -0.3 + 0.02 r^2.

    From the middle of A's top, B's far side (0.2 mm ahead) is closer than its underside
    (0.3 mm behind): only the facing rule reads the overlap. Contact where the gap is
    below 0.01 mm: r^2 < 0.31 / 0.02, area 15.5 pi; overlap 0.3 - 0.02 r^2 for r^2 < 15.
    """
    a = box((10, 10, 1), (0, 0, -0.5), max_edge=0.4, label="surface_a")
    b = slab(lambda x, y: -0.3 + 0.02 * (x * x + y * y), 0.5)
    return a, b


def test_closed_solids_are_measured_on_their_facing_sides(ctx):
    a, b = overlapped_thin_slab()
    out = run(ctx, a, b, both=True)
    expected_area = 15.5 * np.pi
    assert out["contact_area"] == pytest.approx(expected_area, rel=0.01)
    assert out["max_overlap"] == pytest.approx(0.3, abs=1e-4)
    assert out["mean_overlap"] == pytest.approx(2 * np.pi * 1.125 / expected_area, rel=0.02)
    assert out["contact_area_b"] == pytest.approx(expected_area, rel=0.02)
    assert out["contact_centroid_x"] == pytest.approx(0.0, abs=0.02)
    # The fraction stays relative to the whole closed surface, as given.
    assert out["contact_fraction"] == pytest.approx(100 * out["contact_area"] / a.to_trimesh().area)
    assert ctx.report["surface_a_facing_area_mm2"] == pytest.approx(100.0)
    assert "in_contact" in out["surface_b"].vertex_fields


def test_facing_faces_keep_the_underside_and_reject_a_ray_leaving_the_other_solid():
    a, b = overlapped_thin_slab()
    facing = facing_faces(b.vertices, b.faces, a.vertices, a.faces, behind=1.0, max_gap=2.0)
    normal_z = b.to_trimesh().face_normals[:, 2]
    centroid = b.vertices[b.faces].mean(axis=1)
    over_a = (np.abs(centroid[:, :2]) < 4.6).all(axis=1)
    # The top's backed-off rays start inside A and leave it through A's top: same direction, rejected.
    assert facing[(normal_z < -0.5) & over_a].all() and not facing[normal_z > -0.5].any()
    a_facing = facing_faces(a.vertices, a.faces, b.vertices, b.faces, behind=1.0, max_gap=2.0)
    assert np.all(a.to_trimesh().face_normals[a_facing, 2] > 0.99)


# Kernel behaviour ------------------------------------------------------------------------


def test_without_both_the_b_results_are_nan_and_b_is_unchanged(ctx):
    b = plane_b(lambda x, y: 0.005 + 0 * x)
    out = run(ctx, surface_a(), b)
    assert np.isnan(out["contact_area_b"]) and np.isnan(out["contact_fraction_b"])
    assert out["surface_b"] is b
    assert set(out["surface_a"].vertex_fields) == {"gap", "in_contact", "overlap"}


def test_a_scan_keeps_its_vertex_normals_as_a_fact_for_later_steps(ctx):
    # A flat patch tilted by a known rotation: every vertex normal is the rotated +z.
    angle = np.radians(20.0)
    rotation = np.array([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]])
    flat = surface_a()
    a = Mesh.from_arrays(flat.vertices @ rotation.T, flat.faces, label="surface_a")
    b = Mesh.from_arrays((plane_b(lambda x, y: 0.005 + 0 * x).vertices) @ rotation.T, plane_b(lambda x, y: 0 * x).faces)
    first = run(ctx, a, b)
    pushed = first["surface_a"]
    normals = pushed.fact("vertex_normals", lambda: None)
    assert normals is not None and not normals.flags.writeable
    assert np.allclose(normals, rotation @ [0.0, 0.0, 1.0], atol=1e-12)
    # A second run on meshes that carry the facts measures the same, to the last bit.
    again = run(ctx, pushed, b)
    assert again["contact_area"] == first["contact_area"] == pytest.approx(100.0, rel=1e-9)
    assert np.array_equal(again["surface_a"].vertex_fields["gap"], pushed.vertex_fields["gap"], equal_nan=True)


def test_no_contact_is_warned_about_and_reported_as_nan_where_undefined(ctx):
    out = run(ctx, surface_a(), plane_b(lambda x, y: 3.0 + 0 * x))
    assert out["contact_area"] == 0.0
    # No region: no overlap depth either (null in the results, never a silent 0).
    assert np.isnan(out["max_overlap"]) and np.isnan(out["mean_overlap"]) and np.isnan(out["contact_centroid_x"])
    assert any("no contact found" in w for w in ctx.warnings)
    assert ctx.report["surface_a_smallest_abs_gap_mm"] == pytest.approx(3.0)


def test_the_same_surface_twice_is_refused_not_read_as_contact(ctx):
    # A file given twice lies on itself with its normals the same way: 100 % "contact" before.
    a = surface_a()
    with pytest.raises(KernelError, match="lies on .* with the same orientation: 100 % .*one surface given twice"):
        run(ctx, a, a.replace(label="surface_b"))
    # Touching surfaces that face each other are contact, however much of A touches.
    facing = rect_patch(0, 10, 0, 10, 20, 20, facing_down=True)
    assert run(ctx, a, facing)["contact_fraction"] == pytest.approx(100, abs=0.5)  # all but the border


def test_a_b_whose_file_also_holds_a_is_refused(ctx):
    # A combined export of a joint's cartilages (the opposing surface plus A itself, off by rounding).
    a = surface_a()
    opposing = plane_b(lambda x, y: 0.005 + 0 * x)
    copy = a.vertices + 1e-7
    combined = Mesh.from_arrays(np.r_[opposing.vertices + [0, 0, 3], copy],
                                np.r_[opposing.faces, a.faces + opposing.n_vertices], label="surface_b")
    with pytest.raises(KernelError, match="same orientation") as refused:
        run(ctx, a, combined)
    assert "split it first" in refused.value.hint


def test_a_vertex_far_from_b_with_its_closest_point_beside_it_is_no_overlap():
    # A part of A turned away from B, 1.2-3 mm under it (the side of a tibial plateau under the
    # condyle): B lies behind those vertices, 79 degrees off their normals. Read as overlaps deeper
    # than eps2 they were "too deep" (a registration warning); next to vertices in contact the
    # clipping then ran a contact band through the triangles between (on the Lenhart knee: 1.3 mm^2
    # of false area and max_overlap exactly eps2).
    patch = surface_a()
    y = np.linspace(0, 10, 21)
    z = np.linspace(-1.2, -3, 7)  # all of it deeper than eps2 under B
    yy, zz = np.meshgrid(y, z, indexing="ij")
    wall = np.column_stack([10.0 + 0.2 * zz.ravel(), yy.ravel(), zz.ravel()])  # leans under B
    idx = np.arange(len(wall)).reshape(yy.shape)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    wall_faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    normal = np.cross(wall[wall_faces[0, 1]] - wall[wall_faces[0, 0]], wall[wall_faces[0, 2]] - wall[wall_faces[0, 0]])
    if normal[0] < 0:
        wall_faces = wall_faces[:, ::-1]  # outward: +x, and slightly down
    a_mesh = Mesh.from_arrays(np.r_[patch.vertices, wall + [1e-9, 0, 0]],
                              np.r_[patch.faces, wall_faces + patch.n_vertices], label="surface_a")
    b_mesh = plane_b(lambda x, y: 0.005 + 0 * x, x1=14.0, nx=27)
    result = measure(a_mesh, b_mesh)
    alone = measure(patch, b_mesh)
    assert result.too_deep_vertices == 0 and result.beside_vertices == len(wall)
    assert result.region.max_overlap < EPS2
    assert result.region.area == pytest.approx(alone.region.area, rel=1e-9)


def test_inconsistent_winding_is_refused(ctx):
    a = surface_a()
    faces = a.faces.copy()
    faces[0] = faces[0, ::-1]
    with pytest.raises(KernelError, match="inconsistent winding"):
        run(ctx, Mesh.from_arrays(a.vertices, faces), plane_b(lambda x, y: 0.0 * x))


# Synthetic specimens with analytic truth --------------------------------------------------


@pytest.fixture(scope="module")
def specimen(tmp_path_factory):
    made = {}

    def make(faces, seed=0, noise=0.0):
        key = (faces, seed, noise)
        if key not in made:
            folder = tmp_path_factory.mktemp(f"contact_{faces}_{seed}_{noise}")
            params = SpecimenParams.create("contact", faces=faces, seed=seed, noise_mm=noise)
            generate_specimen(params, folder, resolution=TRUTH_RESOLUTION)
            meshes = [Mesh.from_arrays(*read_mesh(folder / f"{name}.ply"), label=name)
                      for name in ("surface_a", "surface_b")]
            made[key] = (load_truth(folder), *meshes, folder)
        return made[key]

    return make


@pytest.mark.parametrize("faces, seed, noise", [(5000, 1, 0.0), (20000, 2, 0.0), (8000, 3, 0.01), (20000, 4, 0.01)])
def test_synth_contact_area_within_two_percent_of_truth(specimen, faces, seed, noise):
    truth, a, b, _ = specimen(faces, seed, noise)
    surface = OpposingSurface(b.vertices, b.faces)
    for eps1, eps2 in ((EPS1, EPS2), (0.2, 1.0), (0.5, 0.1)):
        expected = truth.contact_truth(eps1, eps2)["contact_area"]
        result = measure_contact(a.vertices, a.faces, surface, eps1=eps1, eps2=eps2)
        assert result.region.area == pytest.approx(expected, rel=0.02), (eps1, eps2)
    # With eps2 = 0.1 below the 0.3 mm overlap the region ends on the iso-line overlap = eps2.
    assert result.region.max_overlap == pytest.approx(0.1, abs=1e-9)
    # The specimen is symmetric about the xz plane.
    assert abs(result.region.centroid[1]) < 0.05
    clean = measure_contact(a.vertices, a.faces, surface)
    assert clean.region.max_overlap == pytest.approx(truth["max_overlap_depth"], abs=0.01 + 3 * noise)


def test_clipping_converges_at_second_order_and_per_triangle_does_not(specimen):
    errors = {"clip": [], "triangle": []}
    for faces in (2500, 10000, 40000):  # the mesh spacing halves at each step
        truth, a, b, _ = specimen(faces, seed=5)
        surface = OpposingSurface(b.vertices, b.faces)
        for method in errors:
            area = measure_contact(a.vertices, a.faces, surface, method=method).region.area
            errors[method].append(abs(area / truth["contact_area"] - 1))
    clip, triangle = np.array(errors["clip"]), np.array(errors["triangle"])
    # The criterion (measured: 3.5x to 20x), down to where the exact sub-triangle gaps
    # (refine.py, REFINE_SHARE of eps1) hold the error: 5.6e-5 and 6.1e-5 at 10k and 40k faces.
    assert np.all(clip[1:] <= np.maximum(clip[:-1] / 2, 1e-4)), clip
    assert clip[-1] < 1e-4
    assert np.all(triangle[1:] > triangle[:-1] / 3), triangle  # first order: about 2x
    assert np.all(triangle > 5 * clip)


def test_table3_denoising_barely_moves_the_contact_fraction(specimen, ctx):
    truth, a, b, _ = specimen(20000, seed=6, noise=0.02)

    def fraction(iterations):
        meshes = [denoise(ctx, m, iterations=iterations, sigma_c_mm=0.0, sigma_s_mm=0.03,
                          preserve_volume=False)[0] for m in (a, b)]
        region = measure(*meshes).region
        return 100 * region.area / meshes[0].to_trimesh().area

    raw, smoothed = fraction(0), fraction(5)
    assert abs(smoothed - raw) < 0.5
    assert raw == pytest.approx(truth["contact_fraction"], abs=0.5)


# Pipeline ---------------------------------------------------------------------------------


def test_pipeline_validates(capsys):
    assert main(["validate", str(PIPELINE)]) == 0
    assert "ok" in capsys.readouterr().out


def test_pipeline_places_b_by_its_matrix_and_saves_the_maps(specimen, cli, tmp_path):
    truth, a, b, folder = specimen(5000, seed=1)
    rotation, _ = np.linalg.qr(np.random.default_rng(2).normal(size=(3, 3)))
    rotation *= np.sign(np.linalg.det(rotation))
    moved = np.eye(4)
    moved[:3, :3], moved[:3, 3] = rotation, [40.0, -3.0, 12.5]
    trimesh.Trimesh(b.vertices @ rotation.T + moved[:3, 3], b.faces, process=False).export(tmp_path / "moved_b.ply")
    np.savetxt(tmp_path / "pose_b.txt", np.linalg.inv(moved), delimiter=",", header="moved_b back into A's frame")
    out = tmp_path / "out"
    document = cli("run", PIPELINE, folder / "surface_a.ply", tmp_path / "moved_b.ply", "--set",
                   f"transform_b={tmp_path / 'pose_b.txt'}", "--out", out, "--json", check_json=True)
    results = document["results"]
    direct = measure(a, b).region
    assert results["contact_area"] == {"value": pytest.approx(direct.area, rel=1e-5), "unit": "mm^2"}
    assert results["contact_fraction"]["value"] == pytest.approx(truth["contact_fraction"], rel=0.02)
    assert results["max_overlap"]["unit"] == "mm" and results["contact_centroid_z"]["unit"] == "mm"
    assert (out / "overlap_map.png").stat().st_size > 10000
    saved = trimesh.load(out / "surface_a_gap.ply", process=False)
    assert "gap" in saved.metadata["_ply_raw"]["vertex"]["data"].dtype.names


@pytest.mark.parametrize("noise", [0.02, 0.03])
def test_pipeline_denoising_removes_the_area_noise_adds(specimen, cli, noise):
    # Noise above eps1 roughens A: its area, and the contact area with it, grow by
    # 1.5 % (0.02 mm) to 3 % (0.03 mm) while the contact fraction stays right.
    truth, _, _, folder = specimen(20000, seed=4, noise=noise)
    area = {iterations: cli("run", PIPELINE, folder, "--set", f"denoise_iterations={iterations}", "--json",
                            check_json=True)["results"]["contact_area"]["value"] / truth["contact_area"] - 1
            for iterations in (0, 5)}
    assert area[0] > 0.01 and abs(area[5]) < 0.002


def test_real_tibia_contact_keeps_both_plateaus(real_data, cli, tmp_path):
    # The tibial cartilage is two plateaus: the pipeline measures both (it kept the larger one
    # only, and reported its contact as a share of that half). B is the femoral cartilage: the
    # largest of the three parts of the combined export, whose two tibial parts are A's surface.
    knee = real_data / "knee-lenhart2015"
    combined = Mesh.from_arrays(*read_mesh(knee / "combined_tibia_femur_cartilage.stl"))
    femoral = combined.submesh(combined.face_labels == np.argmax(np.bincount(combined.face_labels)))
    from cartpipe.meshio import write_mesh

    write_mesh(femoral, tmp_path / "femoral.ply")
    tibia = knee / "lenhart2015-R-tibia-cartilage.stl"
    document = cli("run", PIPELINE, tibia, tmp_path / "femoral.ply", "--set", "units=m", "--out", tmp_path / "knee",
                   "--json", check_json=True)
    results = document["results"]
    tibia_area = Mesh.from_arrays(*read_mesh(tibia)).area * 1e6  # m^2 -> mm^2
    kept = next(s for s in document["steps"] if s["kernel"] == "drop_debris")["report"]["parts_kept"]
    assert len(kept) == 2
    area = results["contact_area"]["value"]
    assert results["contact_fraction"]["value"] == pytest.approx(100 * area / tibia_area, rel=1e-6)
    # Both plateaus touch the femur: more than either one alone (70 and 98 mm^2 by an independent split).
    assert area > 150
    # The combined export itself as B is refused: its tibial parts are A.
    refused = cli("run", PIPELINE, tibia, knee / "combined_tibia_femur_cartilage.stl", "--set", "units=m",
                  "--out", tmp_path / "refused")
    assert refused.returncode == 2 and "one surface given twice" in refused.stderr


def test_real_hip_contact_grows_with_eps1(real_data, cli, ctx, tmp_path):
    folder = real_data / "hip-libhip-m3"
    areas = {}
    for tag in ("w_gap", "wo_gap"):
        a, b = (Mesh.from_arrays(*read_mesh(folder / f"m3_cg_jnt_rhip_{part}_{tag}.stl"), label=part)
                for part in ("fc", "ac"))
        areas[tag] = [run(ctx, a, b, eps1_mm=eps1)["contact_area"] for eps1 in (0.01, 0.1, 0.2, 0.5)]
        assert np.all(np.diff(areas[tag]) > 0), areas
    # With a gap of at least 0.057 mm nothing touches at eps1 = 0.01; without it the surfaces coincide.
    assert areas["w_gap"][0] == 0.0 and 300 < areas["wo_gap"][0] < 1000
    assert 200 < areas["w_gap"][2] < 800 and areas["w_gap"][3] < 2000
    document = cli("run", PIPELINE, folder / "m3_cg_jnt_rhip_fc_w_gap.stl", folder / "m3_cg_jnt_rhip_ac_w_gap.stl",
                   "--set", "eps1_mm=0.2", "--out", tmp_path / "hip", "--json", check_json=True)
    assert document["results"]["contact_area"]["value"] == pytest.approx(areas["w_gap"][2], rel=1e-9)
    contact_step = next(s for s in document["steps"] if s["kernel"] == "contact")
    assert contact_step["report"]["surface_a_closed"] and contact_step["report"]["surface_b_closed"]
    json.dumps(document)  # the result document is plain JSON


def test_real_hip_contact_does_not_depend_on_the_triangulation(real_data, ctx):
    """m3 without gap: the two surfaces coincide, so the chords of their triangles (sags ~0.02-0.04 mm) decide.

    With the gap linear inside each triangle the area was 687.9 mm^2 on A, 411.8 on A split once
    (the same geometry) and 60.8 mm^2 measured on B; an independent sampling of the exact signed
    distance (36 points per triangle of A) gives 349 mm^2.
    """
    import trimesh

    folder = real_data / "hip-libhip-m3"
    a, b = (Mesh.from_arrays(*read_mesh(folder / f"m3_cg_jnt_rhip_{part}_wo_gap.stl"), label=part)
            for part in ("fc", "ac"))
    fine = trimesh.Trimesh(a.vertices, a.faces, process=False).subdivide()
    fine = Mesh.from_arrays(fine.vertices, fine.faces, label="fc")
    out = run(ctx, a, b, both=True)
    again = run(ctx, fine, b)
    assert out["contact_area"] == pytest.approx(349.0, rel=0.03)
    assert again["contact_area"] == pytest.approx(out["contact_area"], rel=0.02)
    assert out["contact_area_b"] == pytest.approx(out["contact_area"], rel=0.05)


def sphere_caps(subdivisions, radius=20.0):
    """A: the top cap of a sphere (normals out); B: the same sphere's cap, rotated (another mesh), normals in."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    turned = sphere.copy()
    turned.apply_transform(trimesh.transformations.rotation_matrix(0.3, [1.0, 0.7, 0.2]))
    caps = []
    for mesh, label in ((sphere, "surface_a"), (turned, "surface_b")):
        keep = mesh.triangles_center[:, 2] > (0.8 if label == "surface_a" else 0.6) * radius
        faces = mesh.faces[keep]
        caps.append(Mesh.from_arrays(mesh.vertices, faces if label == "surface_a" else faces[:, ::-1], label=label))
    return caps


def test_touching_surfaces_coarser_than_eps1_are_warned_about(ctx):
    # Two meshes of one sphere (r 20 mm): where they touch, the gap between them is their chord
    # sags (edges 6 mm: ~0.2 mm), so at eps1 0.01 mm the area is the triangulations'.
    ctx.warnings.clear()
    out = run(ctx, *sphere_caps(2))
    assert out["contact_area"] > 0
    assert any("chord sag" in w and "depends on the triangulation" in w for w in ctx.warnings)
    sag = ctx.report["surface_a_triangulation_sag_mm"]
    assert 0.2 < sag < 1.0
    # Spheres that overlap by more than their sags (the synthetic pair at 2000 faces: sags 0.0125 mm,
    # mean overlap 0.16 mm) have the contact's extent set by the overlap: 256.15 mm^2 for 256.97, no word.
    generate_specimen(SpecimenParams.create("contact", faces=2000, seed=0), ctx.pipeline_dir / "coarse")
    a, b = (Mesh.from_arrays(*read_mesh(ctx.pipeline_dir / "coarse" / f"surface_{x}.ply"), label=f"surface_{x}")
            for x in "ab")
    ctx.warnings.clear()
    run(ctx, a, b)
    assert ctx.report["surface_a_triangulation_sag_mm"] > EPS1 and not any("chord sag" in w for w in ctx.warnings)
    # The same surfaces meshed finely (edges 0.75 mm, sags ~0.004 mm) at a tolerance above that: no word.
    ctx.warnings.clear()
    run(ctx, *sphere_caps(5), eps1_mm=0.02)
    assert ctx.report["surface_a_triangulation_sag_mm"] < 0.02
    assert not any("chord sag" in w for w in ctx.warnings)


def test_real_hip_contact_at_eps1_below_the_meshes_chord_sag_is_warned_about(real_data, ctx):
    # m4 without gap at the default eps1 0.01 mm: the two meshes lie ~0.04 mm off the smooth
    # surfaces where they touch (m3's area moved 352.9 -> 285.5 mm^2 under a remesh of A).
    folder = real_data / "hip-libhip-m4-m7" / "m4"
    a, b = (Mesh.from_arrays(*read_mesh(folder / f"m4_cg_jnt_rhip_{part}_wo_gap.stl"), label=part)
            for part in ("fc", "ac"))
    ctx.warnings.clear()
    run(ctx, a, b)
    assert 0.02 < ctx.report["surface_a_triangulation_sag_mm"] < 0.08
    assert any("chord sag" in w for w in ctx.warnings)
    ctx.warnings.clear()
    run(ctx, a, b, eps1_mm=0.1)
    assert not any("chord sag" in w for w in ctx.warnings)


def knee_tibia_and_femoral_cartilage(folder):
    """The Lenhart tibial cartilage and the femoral cartilage (the largest part of the combined file), trimesh, m."""
    tibia = trimesh.load(folder / "lenhart2015-R-tibia-cartilage.stl")
    combined = trimesh.load(folder / "combined_tibia_femur_cartilage.stl")
    labels = trimesh.graph.connected_component_labels(combined.face_adjacency, node_count=len(combined.faces))
    return tibia, combined.submesh([np.flatnonzero(labels == np.bincount(labels).argmax())], append=True)


def test_real_knee_remeshed_has_no_false_overlap_where_b_border_crosses_a_side_wall(real_data, ctx):
    # The Lenhart tibia against the femoral cartilage, both Loop-subdivided once: in 8 faces that
    # B's border crosses, the side wall's corners inside the border read as gaps (+7.8 mm, they do
    # not face B) and those past it as the rim plane's continued overlap (-7.6 mm): the clipping
    # drew a contact band between them, max_overlap = eps2 (1.0 mm) against a deepest vertex 0.399.
    tibia, femoral = knee_tibia_and_femoral_cartilage(real_data / "knee-lenhart2015")
    a, b = (Mesh.from_arrays(*(lambda m: (m.vertices * 1000.0, m.faces))(mesh.subdivide_loop(iterations=1)),
                             label=label) for mesh, label in ((tibia, "tibia"), (femoral, "femur")))
    out = run(ctx, a, b)
    deepest = float(np.nanmax(out["surface_a"].vertex_fields["overlap"]))
    assert out["max_overlap"] < 0.45 and out["max_overlap"] == pytest.approx(deepest, abs=0.02)
    assert out["contact_area"] == pytest.approx(168.15, rel=0.01)  # the published meshes' area


def test_real_tibia_with_one_plateau_inside_out_is_refused(real_data, ctx):
    # Each plateau's winding is consistent on its own edges, and pooled the vertices read 53 %
    # opposed: 102.7 mm^2 for 168.1 with no word. Judged part by part, the inverted one is named.
    folder = real_data / "knee-lenhart2015"
    tibia, femoral = knee_tibia_and_femoral_cartilage(folder)
    plateau = trimesh.graph.connected_component_labels(tibia.face_adjacency, node_count=len(tibia.faces))
    faces = tibia.faces.copy()
    flip = plateau == np.bincount(plateau).argmax()
    faces[flip] = faces[flip][:, ::-1]
    a = Mesh.from_arrays(tibia.vertices * 1000.0, faces, label="tibia")
    b = Mesh.from_arrays(femoral.vertices * 1000.0, femoral.faces, label="femur")
    with pytest.raises(KernelError, match="this part is inside out"):
        run(ctx, a, b)
    # The patella, which barely touches the femoral cartilage in this pose (50 % opposed pooled), cut in
    # two along its length: no part has 50 mm^2 near and in front of it, so it is judged pooled only.
    patella = trimesh.load(folder / "lenhart2015-R-patella-cartilage.stl")
    along = patella.triangles_center @ np.linalg.svd(patella.vertices - patella.vertices.mean(axis=0))[2][0]
    for share in (0.2, 0.5, 0.8):
        cut = np.quantile(along, share)
        keep = np.abs(along - cut) > 0.6e-3  # a gap of about two rows of faces
        split = Mesh.from_arrays(patella.vertices * 1000.0, patella.faces[keep], label="patella")
        assert split.face_labels.max() >= 1
        assert run(ctx, split, b)["contact_area"] > 0
    assert run(ctx, Mesh.from_arrays(tibia.vertices * 1000.0, tibia.faces, label="tibia"), b)["contact_area"] == \
        pytest.approx(168.15, abs=0.01)


def test_real_knee_both_sides_do_not_read_the_far_femur_as_overlap(real_data, ctx):
    """Femoral vertices 30-47 mm from the plateau, in front of the tibial faces, read as overlaps with
    ``both: true``: a false "deeper than eps2, check the registration" warning, and, eps2 raised as it
    advised (10, 50 mm), a femoral contact of 204.9 and 1653.5 mm^2 (168.1-169.4 at any eps2 by an
    independent check signed by the other surface's face normal)."""
    knee = real_data / "knee-lenhart2015"
    combined = Mesh.from_arrays(*read_mesh(knee / "combined_tibia_femur_cartilage.stl"))
    femoral = combined.submesh(combined.face_labels == np.argmax(np.bincount(combined.face_labels)))
    femoral = femoral.replace(vertices=femoral.vertices * 1000.0, faces=femoral.faces, label="femur")
    tibia = Mesh.from_arrays(*read_mesh(knee / "lenhart2015-R-tibia-cartilage.stl"))
    tibia = tibia.replace(vertices=tibia.vertices * 1000.0, faces=tibia.faces, label="tibia")
    areas = []
    for eps2 in (1.0, 10.0, 50.0):
        ctx.warnings.clear()
        out = run(ctx, tibia, femoral, both=True, eps2_mm=eps2)
        areas.append((out["contact_area"], out["contact_area_b"]))
        assert not any("check the registration" in w for w in ctx.warnings), eps2
    assert areas[0][0] == pytest.approx(168.1, abs=1.0) and areas[0][1] == pytest.approx(169.4, abs=1.0)
    assert all(a == pytest.approx(areas[0], rel=1e-3) for a in areas)


def test_real_hip_contact_does_not_grow_with_an_eps2_deeper_than_the_cartilage(real_data, ctx):
    # m4: 1.5 mm thick solids touching, nothing deeper than 0.08 mm: at eps2 3 mm the far (bone)
    # sides saw each other through both and the area doubled (1606 for 743 mm^2; independent: 737).
    folder = real_data / "hip-libhip-m4-m7" / "m4"
    a, b = (Mesh.from_arrays(*read_mesh(folder / f"m4_cg_jnt_rhip_{part}_wo_gap.stl"), label=part)
            for part in ("fc", "ac"))
    usual, deep = (run(ctx, a, b, eps2_mm=eps2, both=True) for eps2 in (1.0, 3.0))
    assert deep["contact_area"] == pytest.approx(usual["contact_area"], rel=1e-6)
    assert deep["contact_area_b"] == pytest.approx(usual["contact_area_b"], rel=1e-6)
    assert usual["contact_area"] == pytest.approx(737.3, rel=0.02) and deep["max_overlap"] < 0.1


def test_closed_solids_interpenetrating_beyond_eps2_are_warned_about(ctx):
    # A pose whose translation was written in metres put the acetabulum through the femoral head:
    # 25 mm^2 of contact, exit 0, no word (the faces deeper than eps2 are no facing side to count).
    low = trimesh.creation.box(extents=(10, 10, 4)).subdivide().subdivide().subdivide()
    high = trimesh.creation.box(extents=(20, 20, 4)).subdivide().subdivide().subdivide().subdivide()
    a = Mesh.from_arrays(low.vertices, low.faces, label="a")
    for deepest, warned in ((0.6, False), (2.5, True)):
        ctx.warnings.clear()
        # B tilted across A: from a 0.5 mm gap at one edge of A's top to `deepest` inside at the other.
        slope = (deepest + 0.5) / 10.0
        tilt = trimesh.transformations.rotation_matrix(np.arctan(slope), [0, 1, 0])[:3, :3]
        moved = (high.vertices + [0, 0, 2.0]) @ tilt.T + [0, 0, 2.5 - 5.0 * slope]  # bottom: z = c - x slope
        b = Mesh.from_arrays(moved, high.faces, label="b")
        run(ctx, a, b)
        assert any("deeper than eps2" in w and "check the pose" in w for w in ctx.warnings) == warned, deepest
        assert (ctx.report["surface_a_area_inside_other_beyond_eps2_mm2"] > 0) == warned


def test_clipping_what_is_already_clipped_away_is_empty():
    # Sub-triangles all out of range were cut to nothing, and the next cut failed to reshape them.
    polygons = ConvexPolygons.from_triangles(np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]]))
    empty = polygons.clip(np.full((1, 3), -1.0))
    again = empty.clip(np.zeros((1, 0)))
    assert again.areas().tolist() == [0.0]


def test_a_real_pair_half_opposed_at_its_rim_is_warned_about_not_refused(real_data, tmp_path):
    """The Lenhart patella against the femoral cartilage opposes at ~50 % (its rim's closest points lie on far
    parts of the femur): a warning at most, never the inside-out refusal (which a review found at eps2 3 mm)."""
    knee = real_data / "knee-lenhart2015"
    femoral = tmp_path / "femoral_cartilage.stl"
    vertices, faces = read_mesh(knee / "combined_tibia_femur_cartilage.stl")
    labels = edge_connected_face_labels(faces)
    largest = np.argmax(np.bincount(labels, weights=triangle_areas(vertices, faces)))  # the femoral cartilage
    trimesh.Trimesh(vertices, faces[labels == largest], process=False).export(femoral)
    for eps2 in ("1", "3"):
        code = main(["run", str(PIPELINE), str(knee / "lenhart2015-R-patella-cartilage.stl"), str(femoral),
                     "--set", "units=m", "--set", f"eps2_mm={eps2}", "--out", str(tmp_path / f"out{eps2}"), "--quiet"])
        assert code == 0
