import numpy as np
import pytest

from cartpipe.errors import KernelError
from cartpipe.stack import Stack, StackError
from cartpipe.values import Mesh
from cartpipe.geometry.boundary import boundary_loops
from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.closest_point import closest_point_on_triangles
from cartpipe.kernels.distance import distance
from cartpipe.kernels.trim_correspondence import trim_correspondence_kernel
from tests.conftest import grid_patch

KERNEL_DEFAULTS = {p.name: p.default for p in trim_correspondence_kernel.kernel_spec.params}


def trim(ctx, surface, reference, **params):
    """The kernel on both meshes as ``distance`` measured them, with its declared defaults."""
    return trim_correspondence_kernel(ctx, *measured(ctx, surface, reference), **{**KERNEL_DEFAULTS, **params})


def measured(ctx, surface, reference):
    """Both meshes with the `distance` kernel's fields (exact, both directions)."""
    return distance(ctx, surface, reference, method="exact", both=True)


def area(mesh):
    return float(triangle_areas(mesh.vertices, mesh.faces).sum())


def moved(mesh, offset=(0.0, 0.0, 0.0), height=None, label=None):
    vertices = mesh.vertices + offset
    if height is not None:
        vertices[:, 2] = height(vertices)
    return Mesh.from_arrays(vertices, mesh.faces, label=label or mesh.label)


def test_bone_overhang_is_removed_exactly(ctx):
    cartilage = grid_patch(n=20, size=10.0, z=1.0, label="cartilage")
    bone = grid_patch(n=30, size=15.0, label="bone")  # same 0.5 mm grid, 5 mm longer in x and y
    cartilage_out, bone_out, extent, thick, _, *_ = trim(ctx, cartilage, bone,
                                                                        d0_mm=2.0)
    assert cartilage_out.n_faces == cartilage.n_faces
    assert bone_out.n_faces == 800 and bone_out.vertices[:, :2].max() == pytest.approx(10.0)
    assert (extent, thick) == (bone.n_faces - 800, 0)
    assert ctx.report["bone_faces_trimmed_extent"] == bone.n_faces - 800
    assert ctx.report["bone_area_trimmed_extent_mm2"] == pytest.approx(225.0 - 100.0)


def test_borders_of_different_meshes_meet_without_eroding_each_other(ctx):
    # Bone finer, rotated grid and 3 mm wider: the trimmed bone border must end within
    # about half an edge of the cartilage border, on average, and the cartilage must
    # not lose faces to the back-and-forth repetition of criterion (a).
    cartilage = grid_patch(n=20, size=10.0, z=0.8, label="cartilage")
    fine = grid_patch(n=48, size=16.0, label="bone")
    turn = np.radians(7.0)
    rotation = np.array([[np.cos(turn), -np.sin(turn), 0], [np.sin(turn), np.cos(turn), 0], [0, 0, 1]])
    bone = Mesh.from_arrays((fine.vertices - [8.0, 8.0, 0]) @ rotation.T + [5.0, 5.0, 0], fine.faces, label="bone")
    cartilage_out, bone_out, _, _, _, *_ = trim(ctx, cartilage, bone, d0_mm=2.0)
    assert cartilage_out.n_faces == cartilage.n_faces
    edge = 16.0 / 48
    assert abs(area(bone_out) - 100.0) < 40.0 * edge * 0.25  # perimeter x a quarter edge
    assert len(boundary_loops(bone_out.faces)) == 1


def test_thick_border_is_peeled_back_to_d0_and_the_thick_interior_stays(ctx):
    # Cartilage 0.5 mm over the bone, a 3 mm tissue lip on its outer 1 mm and a 3.5 mm
    # dome in the middle: a ring within d0 = 2 mm separates the dome from the border.
    bone = grid_patch(n=40, size=12.0, label="bone")

    def height(v):
        to_border = np.minimum.reduce([v[:, 0] - 1, 11 - v[:, 0], v[:, 1] - 1, 11 - v[:, 1]])
        lip = 3.0 * np.clip(1.0 - to_border, 0, 1)
        dome = 3.0 * np.clip(1.0 - np.hypot(v[:, 0] - 6, v[:, 1] - 6) / 2.0, 0, 1)
        return 0.5 + lip + dome

    cartilage = moved(grid_patch(n=50, size=10.0), offset=(1.0, 1.0, 0.0), height=height, label="cartilage")
    # The lip rises at 72 degrees: seen from the bone under its top, the cartilage is 3.5 cos 72 ~ 1.1 mm
    # away, so it is tissue (one-sided), not a rim 3.5 mm thick. On this 10 mm patch it is a third of
    # the area, over the 20 % at which trimming stops a real specimen.
    cartilage_out, bone_out, _, thick, _, *_ = trim(ctx, cartilage, bone, d0_mm=2.0, max_trimmed_percent=100.0)
    assert thick > 0 and ctx.report["cartilage_faces_trimmed_d0"] > 0
    border = np.unique(np.concatenate(boundary_loops(cartilage_out.faces)))
    assert cartilage_out.vertex_fields["distance"][border].max() <= 2.0
    assert cartilage_out.vertex_fields["distance"].max() == pytest.approx(3.5, abs=0.05)  # dome kept
    # Only the lip went: every removed face lies in the outer 1 mm.
    kept = {tuple(np.round(c, 9)) for c in cartilage_out.vertices[cartilage_out.faces].mean(axis=1)}
    centre = cartilage.vertices[cartilage.faces].mean(axis=1)
    removed = np.array([tuple(np.round(c, 9)) not in kept for c in centre])
    to_border = np.minimum.reduce([centre[:, 0] - 1, 11 - centre[:, 0], centre[:, 1] - 1, 11 - centre[:, 1]])
    assert removed.any() and to_border[removed].max() < 1.0


def test_a_layer_thicker_than_d0_stays_and_the_papers_rule_fails_clearly(ctx):
    # A flat 1 mm layer is as thick seen from either surface: it is cartilage, whatever d0.
    cartilage = grid_patch(n=10, size=5.0, z=1.0, label="cartilage")
    bone = grid_patch(n=10, size=5.0, label="bone")
    kept, _, _, thick, _, cartilage_share, bone_share = trim(ctx, cartilage, bone, d0_mm=0.5)
    assert kept.n_faces == cartilage.n_faces and thick == 0 and cartilage_share == bone_share == 0.0
    # The paper's rule peels it all from the border inwards.
    with pytest.raises(KernelError, match=r"d0 = 0.5 mm is too small for this specimen") as error:
        trim(ctx, cartilage, bone, d0_mm=0.5, d0_everywhere=True)
    assert "raise d0_mm" in error.value.hint


def test_surfaces_side_by_side_do_not_overlap(ctx):
    cartilage = moved(grid_patch(n=10, size=5.0, z=1.0), offset=(20.0, 0.0, 0.0), label="cartilage")
    bone = grid_patch(n=10, size=5.0, label="bone")
    with pytest.raises(KernelError, match="do not overlap"):
        trim(ctx, cartilage, bone, d0_mm=2.0)


def test_a_hole_in_one_surface_is_not_copied_into_the_other(ctx):
    # Cartilage over a bone with a 2 mm hole: the cartilage faces over the hole have
    # their nearest neighbours on the hole's rim but do not reach the cartilage border.
    bone = grid_patch(n=30, size=10.0, label="bone")
    centre = bone.vertices[bone.faces].mean(axis=1)
    bone = bone.submesh(np.hypot(centre[:, 0] - 5, centre[:, 1] - 5) > 1.0)
    cartilage = grid_patch(n=25, size=10.0, z=0.3, label="cartilage")
    cartilage_out, bone_out, extent, _, _, *_ = trim(ctx, cartilage, bone, d0_mm=2.0)
    assert extent == 0 and cartilage_out.n_faces == cartilage.n_faces and bone_out.n_faces == bone.n_faces


def test_fields_describe_the_trimmed_partner(ctx):
    cartilage = moved(grid_patch(n=24, size=10.0), offset=(0, 0, 0.7),
                      height=lambda v: 0.7 + 0.05 * v[:, 0], label="cartilage")
    bone = moved(grid_patch(n=33, size=14.0), offset=(-2.0, -1.0, 0.0), label="bone")
    trimmed = trim(ctx, cartilage, bone, d0_mm=2.0)[:2]
    assert ctx.report["cartilage_vertices_recomputed"] > 0
    fresh = measured(ctx, trimmed[0].replace(vertex_fields={}), trimmed[1].replace(vertex_fields={}))
    for got, want in zip(trimmed, fresh):
        other = fresh[1] if got.label == "cartilage" else fresh[0]
        np.testing.assert_allclose(got.vertex_fields["distance"], want.vertex_fields["distance"], atol=1e-12)
        np.testing.assert_allclose(got.vertex_fields["closest_point"], want.vertex_fields["closest_point"],
                                   atol=1e-9)
        assert np.array_equal(got.vertex_fields["closest_on_boundary"], want.vertex_fields["closest_on_boundary"])
        # Face indices point into the trimmed partner: the closest point lies on that face.
        assert got.vertex_fields["closest_face"].max() < other.n_faces
        face = other.vertices[other.faces[got.vertex_fields["closest_face"]]]
        on_face, _ = closest_point_on_triangles(got.vertices, face[:, 0], face[:, 1], face[:, 2])
        np.testing.assert_allclose(on_face, got.vertex_fields["closest_point"], atol=1e-9)


def test_declaration_needs_distance_fields_and_a_positive_d0():
    spec = trim_correspondence_kernel.kernel_spec
    stack = Stack()
    stack.push(grid_patch(label="cartilage"))
    stack.push(grid_patch(label="bone"))
    with pytest.raises(StackError, match="distance"):
        stack.take(spec)
    with pytest.raises(ValueError):
        spec.param("d0_mm").check(0.0)
    for angle in (0.0, 91.0):
        with pytest.raises(ValueError):
            spec.param("wall_angle_deg").check(angle)
    spec.param("wall_angle_deg").check(90.0)
    assert [(o.name, o.unit) for o in spec.pushes[2:]] == [
        ("faces_trimmed_extent", "count"), ("faces_trimmed_d0", "count"), ("faces_trimmed_wall", "count"),
        ("surface_trimmed_percent", "%"), ("reference_trimmed_percent", "%")]
    for name, bad in (("normal_radius_mm", -0.1), ("max_trimmed_percent", 101.0)):
        with pytest.raises(ValueError):
            spec.param(name).check(bad)


def border_distance(v, size=10.0):
    return np.minimum.reduce([v[:, 0], size - v[:, 0], v[:, 1], size - v[:, 1]])


def test_layer_thinning_to_its_rim_at_an_angle_keeps_its_border(ctx):
    # 0.3 mm at the rim, thickening by 0.54 mm per mm inwards, over the same grid: seen
    # from the bone, the cartilage's closest points lie outwards by half the thickness,
    # so criterion (a) takes at most the bone's outer row. Judged again against borders
    # it has just moved, it would eat the rims of both surfaces one after the other
    # until nothing was left.
    bone = grid_patch(n=30, size=10.0, label="bone")
    cartilage = moved(grid_patch(n=30, size=10.0), height=lambda v: 0.3 + 0.54 * border_distance(v),
                      label="cartilage")
    cartilage_out, bone_out, extent, thick, _, *_ = trim(ctx, cartilage, bone,
                                                                        d0_mm=2.0)
    assert cartilage_out.n_faces == cartilage.n_faces
    outer_row = 4 * 10.0 * (10.0 / 30)
    assert area(bone) - outer_row <= area(bone_out) < area(bone) and thick == 0


def test_a_rim_thicker_than_d0_stays_and_peeling_it_stops_the_run(ctx):
    # 1.5 mm at the border, 0.5 mm 2 mm inside, 3 mm in the middle (the rim tilts by 14
    # degrees): a cartilage rim thicker than d0 = 1 mm, kept whole by default.
    bone = grid_patch(n=30, size=10.0, label="bone")

    def height(v):
        d = border_distance(v)
        return np.where(d < 2.0, 1.5 - 0.5 * d, 0.5 + 2.5 * (d - 2.0) / 3.0)

    cartilage = moved(grid_patch(n=30, size=10.0), height=height, label="cartilage")
    kept, _, _, thick, _, cartilage_share, bone_share = trim(ctx, cartilage, bone, d0_mm=1.0)
    assert kept.n_faces == cartilage.n_faces and thick == 0 and (cartilage_share, bone_share) == (0.0, 0.0)
    # The paper's rule peels the outer millimetre, a third of the area: not a plain success.
    with pytest.raises(KernelError, match=r"removed 3\d % of 'cartilage' and 3\d % of 'bone' \(limit 20 %") as error:
        trim(ctx, cartilage, bone, d0_mm=1.0, d0_everywhere=True)
    assert "raise d0_mm" in error.value.hint and "max_trimmed_percent=100" in error.value.hint
    # Allowed explicitly, it runs and pushes the shares.
    peeled, _, _, thick, _, cartilage_share, bone_share = trim(ctx, cartilage, bone, d0_mm=1.0, d0_everywhere=True,
                                                               max_trimmed_percent=100.0)
    assert 0.55 < area(peeled) / area(cartilage) < 0.75 and thick > 0
    assert 25.0 < cartilage_share < 45.0 and 25.0 < bone_share < 45.0


def flap(v, width=0.5, height=1.4, size=10.0):
    """Tissue standing up within ``width`` of the cartilage border: (1 - d / width)^2 x height."""
    return height * np.clip(1.0 - border_distance(v, size) / width, 0, 1) ** 2


def test_tissue_wall_below_d0_goes_and_so_does_the_bone_overhang_under_it(ctx):
    # Cartilage 0.5 mm over a bone 1.25 mm wider on each side, with a 1.4 mm flap on its
    # outer 0.5 mm (1.9 mm thick at the border, below d0, so (b) sees nothing there): the
    # bone's overhang has its closest points on the flap, not on the cartilage border,
    # and (a) alone keeps it all.
    bone = moved(grid_patch(n=50, size=12.5), offset=(-1.25, -1.25, 0.0), label="bone")
    cartilage = moved(grid_patch(n=40, size=10.0), height=lambda v: 0.5 + flap(v), label="cartilage")
    measured_pair = measured(ctx, cartilage, bone)
    walls_kept = trim_correspondence_kernel(ctx, *measured_pair, **{**KERNEL_DEFAULTS, "wall_angle_deg": 90.0})
    assert area(walls_kept[1]) > 12.5 ** 2 - 2.0  # of the 56 mm^2 overhang, (a) takes a few corner faces
    # On this small patch the flap's band and the overhang are 30 % of the bone (a real specimen stops at 20 %).
    allowed = {**KERNEL_DEFAULTS, "max_trimmed_percent": 100.0}
    cartilage_out, bone_out, extent, _, wall, *_ = trim_correspondence_kernel(ctx, *measured_pair, **allowed)
    assert ctx.report["cartilage_faces_trimmed_d0"] == 0 and ctx.report["cartilage_faces_trimmed_wall"] > 0
    assert ctx.report["bone_faces_trimmed_wall"] > 0 and extent > 0
    assert wall == ctx.report["cartilage_faces_trimmed_wall"] + ctx.report["bone_faces_trimmed_wall"]
    # The flap's two rows of faces (both steeper than 45 degrees) go, and the flat 9 x 9 mm
    # stays (but for a corner triangle or two).
    assert area(cartilage_out) == pytest.approx(81.0, abs=0.1)
    assert cartilage_out.vertex_fields["distance"].max() == pytest.approx(0.5)
    # The bone ends within about one of its 0.25 mm rows of the cartilage's new border.
    assert abs(area(bone_out) - 81.0) < 36.0 * 0.25
    assert len(boundary_loops(bone_out.faces)) == 1


def test_rim_thinning_steeply_to_the_bone_is_not_a_wall(ctx):
    # 1 mm thick, thinning to 0.05 mm over the outer 0.4 mm (up to 78 degrees), over a
    # bone 1.25 mm wider: the steep rim's border is nearer the bone than where it begins,
    # so it converges and stays; the overhang goes by (a) as without criterion (c).
    bone = moved(grid_patch(n=50, size=12.5), offset=(-1.25, -1.25, 0.0), label="bone")
    cartilage = moved(grid_patch(n=40, size=10.0),
                      height=lambda v: 1.0 - 0.95 * np.clip(1.0 - border_distance(v) / 0.4, 0, 1) ** 2,
                      label="cartilage")
    measured_pair = measured(ctx, cartilage, bone)
    walls_off = trim_correspondence_kernel(ctx, *measured_pair, **{**KERNEL_DEFAULTS, "wall_angle_deg": 90.0})
    cartilage_out, bone_out, _, _, wall, *_ = trim_correspondence_kernel(ctx, *measured_pair, **KERNEL_DEFAULTS)
    assert ctx.report["cartilage_faces_trimmed_wall"] == 0 and ctx.report["bone_faces_trimmed_wall"] == 0
    assert wall == 0 and cartilage_out.n_faces == cartilage.n_faces
    assert bone_out.n_faces == walls_off[1].n_faces and area(bone_out) < 100.0


def test_noise_at_the_papers_level_finds_no_walls_at_the_declared_scale(ctx):
    # A flat 1 mm layer, 0.1 mm grids, 0.03 mm vertex noise on both surfaces: one-ring
    # normals stand faces up at the border (8 % of the area goes as "walls"); the normals
    # at 1 mm find none and keep every face.
    rng = np.random.default_rng(1)

    def noisy(mesh):
        return Mesh.from_arrays(mesh.vertices + np.c_[np.zeros((mesh.n_vertices, 2)),
                                                      rng.normal(0.0, 0.03, mesh.n_vertices)],
                                mesh.faces, label=mesh.label)

    bone, cartilage = noisy(grid_patch(n=100, label="bone")), noisy(grid_patch(n=100, z=1.0, label="cartilage"))
    raw = trim(ctx, cartilage, bone, normal_radius_mm=0.0, max_trimmed_percent=100.0)
    assert raw[4] > 1000 and area(raw[0]) < 0.95 * area(cartilage)
    kept, bone_kept, _, thick, wall, cartilage_share, bone_share = trim(ctx, cartilage, bone)
    assert wall == thick == 0 and (cartilage_share, bone_share) == (0.0, 0.0)
    # (a) still trims a few border faces whose nearest neighbours noise put on the other border.
    assert area(kept) > 0.98 * area(cartilage) and area(bone_kept) > 0.98 * area(bone)
