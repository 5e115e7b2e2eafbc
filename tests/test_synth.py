"""Synthetic specimens: the truth is exact and converged, and the scans look like scans."""

from __future__ import annotations

import argparse
import dataclasses
import doctest
import json
from pathlib import Path

import numpy as np
import pytest
import scipy.optimize
import scipy.sparse
import scipy.sparse.csgraph
import trimesh

import cartpipe.apps.synth
import cartpipe.apps.synth.geometry
import cartpipe.apps.synth.meshing
import cartpipe.apps.synth.specimens
from cartpipe.errors import UserError
from cartpipe.apps.synth import (
    CONTACT_TABLE,
    SpecimenParams,
    configure_parser,
    contact_truth,
    generate_specimen,
    load_truth,
    run,
)
from cartpipe.apps.synth.geometry import polar_quadrature
from cartpipe.apps.synth.specimens import CONTACT_RESOLUTION, LAYER_RESOLUTION, ContactModel, LayerModel, build_model

COMMITTED = Path(__file__).resolve().parents[1] / "data" / "synthetic"
SCAN_ARTIFACTS = dict(noise_mm=0.01, holes=3, fragments=2, overhang_mm=1.5, tissue_mm=2.5)


def relative_differences(values: dict, reference: dict) -> dict:
    """Relative difference per key (absolute where the reference is 0)."""
    return {k: abs(values[k] - reference[k]) / (abs(reference[k]) or 1.0) for k in reference}


def synth_cli(*argv) -> int:
    parser = argparse.ArgumentParser()
    configure_parser(parser)
    return run(parser.parse_args([str(a) for a in argv]))


def boundary_loops(mesh: trimesh.Trimesh) -> list[np.ndarray]:
    """Vertex indices of each boundary loop."""
    edges, counts = np.unique(np.sort(mesh.edges, axis=1), axis=0, return_counts=True)
    border = edges[counts == 1]
    n = len(mesh.vertices)
    graph = scipy.sparse.coo_matrix((np.ones(len(border)), (border[:, 0], border[:, 1])), shape=(n, n))
    _, labels = scipy.sparse.csgraph.connected_components(graph, directed=False)
    on_border = np.unique(border)
    return [on_border[labels[on_border] == label] for label in np.unique(labels[on_border])]


def components(mesh: trimesh.Trimesh) -> int:
    return len(trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(mesh.faces))))


def surface_part(mesh: trimesh.Trimesh, facts: dict) -> trimesh.Trimesh:
    """The scanned surface without the fragments (which are appended after it)."""
    return trimesh.Trimesh(mesh.vertices, mesh.faces[: facts["surface_faces"]], process=False)


@pytest.fixture(scope="module")
def clean_layer(tmp_path_factory):
    return load_truth(
        generate_specimen(SpecimenParams.create("layer", faces=8000, seed=5), tmp_path_factory.mktemp("clean"))
    )


@pytest.fixture(scope="module")
def scan_layer(tmp_path_factory):
    params = SpecimenParams.create("layer", faces=8000, seed=6, **SCAN_ARTIFACTS)
    return load_truth(generate_specimen(params, tmp_path_factory.mktemp("scan")))


@pytest.fixture(scope="module")
def contact(tmp_path_factory):
    return load_truth(
        generate_specimen(SpecimenParams.create("contact", faces=8000, seed=7), tmp_path_factory.mktemp("contact"))
    )


# --- the truth is exact ------------------------------------------------------------------


@pytest.mark.parametrize(
    "geometry",
    [
        {},
        {"radius_mm": 12.0, "thickness_mm": 4.0, "cap_half_angle_deg": 75.0},
        {"radius_mm": 35.0, "thickness_mm": 0.3, "cap_half_angle_deg": 20.0, "overhang_mm": 3.0},
    ],
)
def test_sphere_shell_quadrature_matches_closed_form(geometry):
    model = LayerModel(SpecimenParams.create("sphere-shell", **geometry))
    differences = relative_differences(model.quadrature_truth(LAYER_RESOLUTION), model.closed_form_truth())
    assert max(differences.values()) < 1e-6, differences


@pytest.mark.parametrize(
    "options",
    [{}, {"semi_axes_mm": (30.0, 18.0, 14.0), "thickness_asymmetry": (-0.4, 0.3, 0.25), "overhang_mm": 2.0}],
)
def test_layer_truth_converges_when_resolution_doubles(options):
    model = LayerModel(SpecimenParams.create("layer", **options))
    differences = relative_differences(
        model.quadrature_truth(2 * LAYER_RESOLUTION), model.quadrature_truth(LAYER_RESOLUTION)
    )
    assert max(differences.values()) < 1e-5, differences
    _, quadrature = model.truth_sections()
    assert quadrature["estimated_relative_error"] < 1e-5


@pytest.mark.parametrize("options", [{}, {"offset_mm": 1.0, "tilt_deg": 12.0, "overlap_mm": 0.8}])
def test_contact_truth_converges_when_resolution_doubles(options):
    model = ContactModel(SpecimenParams.create("contact", **options))
    model.validate()
    for eps1, eps2 in CONTACT_TABLE:
        fine = model.contact_areas(eps1, eps2, 2 * CONTACT_RESOLUTION)
        differences = relative_differences(model.contact_areas(eps1, eps2, CONTACT_RESOLUTION), fine)
        assert max(differences.values()) < 1e-5, (eps1, eps2, differences)


def test_layer_volume_and_area_match_finite_difference_quadrature():
    """Independent of the analytic derivatives: |det| of the numerically differentiated
    map (p, q, s) -> B + s n, and |S_p x S_q| of the numerically differentiated cartilage."""
    model = LayerModel(SpecimenParams.create("layer"))
    truth = model.quadrature_truth(LAYER_RESOLUTION)
    p, q, w = polar_quadrature(model.region, 40)
    s_nodes, s_weights = np.polynomial.legendre.leggauss(8)
    t = model.thickness.evaluate(p, q)[0]
    h = 1e-6

    def swept(pp, qq, fraction):
        b = model.bone.evaluate(pp, qq)
        return b.points + (fraction * model.thickness.evaluate(pp, qq)[0])[:, None] * b.normals

    volume = 0.0
    for node, weight in zip((s_nodes + 1) / 2, s_weights / 2):
        d_p = (swept(p + h, q, node) - swept(p - h, q, node)) / (2 * h)
        d_q = (swept(p, q + h, node) - swept(p, q - h, node)) / (2 * h)
        d_s = (swept(p, q, node + h) - swept(p, q, node - h)) / (2 * h)  # = t n
        volume += weight * np.sum(w * np.abs(np.einsum("ij,ij->i", np.cross(d_p, d_q), d_s)))
    assert volume == pytest.approx(truth["cartilage_volume"], rel=1e-7)

    points = lambda pp, qq: model.cartilage.evaluate(pp, qq).points  # noqa: E731
    d_p = (points(p + h, q) - points(p - h, q)) / (2 * h)
    d_q = (points(p, q + h) - points(p, q - h)) / (2 * h)
    area = np.sum(w * np.linalg.norm(np.cross(d_p, d_q), axis=1))
    assert area == pytest.approx(truth["cartilage_area"], rel=1e-7)
    assert truth["mean_thickness_2v"] == pytest.approx(2 * volume / (area + truth["bone_area"]), rel=1e-7)
    assert truth["mean_normal_thickness_area_weighted"] == pytest.approx(
        np.sum(w * t * model.bone.evaluate(p, q).area_element) / truth["bone_area"], rel=1e-9
    )


def test_contact_area_without_borders_is_the_spherical_zone_of_a_direct_root_search():
    """With wide caps nothing clips the band; its edges found by brentq on an explicit
    ray-sphere intersection give the area of a spherical zone."""
    params = SpecimenParams.create(
        "contact", cap_a_half_angle_deg=80.0, cap_b_half_angle_deg=80.0, offset_mm=0.0, tilt_deg=0.0, overlap_mm=1.5
    )
    model = ContactModel(params)
    g = params.geometry
    center_b = np.array([0.0, 0.0, -(g.radius_b_mm - g.radius_a_mm + g.overlap_mm)])

    def gap(angle):
        normal = np.array([np.sin(angle), 0.0, np.cos(angle)])
        origin = g.radius_a_mm * normal
        # |origin + s normal - c_B| = R_B, root nearest to the origin
        b = normal @ (origin - center_b)
        return -b + np.sqrt(b * b - (origin - center_b) @ (origin - center_b) + g.radius_b_mm**2)

    def angle_where_gap_is(value):
        return scipy.optimize.brentq(lambda a: gap(a) - value, 0.0, 1.4, xtol=1e-15)

    for eps1, eps2 in [(0.01, 1.0), (0.2, 1.0), (0.5, 0.1)]:
        outer = angle_where_gap_is(eps1)
        inner = angle_where_gap_is(-eps2) if eps2 < g.overlap_mm else 0.0
        zone = 2 * np.pi * g.radius_a_mm**2 * (np.cos(inner) - np.cos(outer))
        result = contact_truth(params, eps1, eps2)
        assert result["contact_area"] == pytest.approx(zone, rel=1e-9)
        assert result["contact_area_without_border_rule"] == pytest.approx(zone, rel=1e-9)
        assert model.gap_band_angle(eps1) == pytest.approx(outer, abs=1e-12)


def test_contact_table_is_monotone_and_the_border_rule_bites(contact):
    rows = contact.document["truth"]["contact_table"]
    for eps2 in (1.0, 0.1):
        areas = [r["contact_area"]["value"] for r in rows if r["eps2"]["value"] == eps2]
        assert len(areas) == 4 and np.all(np.diff(areas) > 0)
    wide, narrow = ([r["contact_area"]["value"] for r in rows if r["eps2"]["value"] == e2] for e2 in (1.0, 0.1))
    # The overlap (0.3 mm) is deeper than eps2 = 0.1: the deepest part drops out.
    assert np.all(np.array(narrow) < np.array(wide))
    assert contact["contact_area"] < contact["contact_area_without_border_rule"]
    assert contact["contact_fraction"] == pytest.approx(100 * contact["contact_area"] / contact["surface_a_area"])
    assert contact["max_overlap_depth"] == 0.3
    assert contact.contact_truth(0.01, 1.0)["contact_area"] == pytest.approx(contact["contact_area"], rel=1e-12)


def test_contact_gap_is_signed_along_a_normal_and_reaches_b(contact):
    model = contact.model
    deepest = model.radius_a * model.axis
    assert contact.gap_at(deepest[None])[0] == pytest.approx(-contact["max_overlap_depth"], abs=1e-12)
    mesh = trimesh.load(contact.path("surface_a"), process=False)
    gap = contact.gap_at(mesh.vertices)
    normals = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1, keepdims=True)  # A is centred at the origin
    hits = mesh.vertices + gap[:, None] * normals
    reached = np.isfinite(gap)
    assert 0.3 < reached.mean() < 1.0  # part of A lies beyond B's border
    # Each hit lies on B's true surface (to the float32 precision of the PLY vertices).
    assert np.max(np.abs(contact.distance_to_true_surface(hits[reached], "surface_b"))) < 1e-5
    assert gap[reached].min() == pytest.approx(-0.3, abs=2e-3)


# --- the scans look like scans ------------------------------------------------------------


def test_mesh_area_converges_to_the_truth_as_faces_grow(tmp_path):
    errors = {"cartilage": [], "bone": []}
    for faces in (2000, 20000, 200000):
        truth = load_truth(
            generate_specimen(SpecimenParams.create("layer", faces=faces, seed=faces), tmp_path / str(faces))
        )
        for name, key in (("cartilage", "cartilage_area"), ("bone", "bone_area")):
            mesh = trimesh.load(truth.path(name), process=False)
            assert abs(len(mesh.faces) - faces) < 0.02 * faces
            errors[name].append(abs(mesh.area / truth[key] - 1))
    for name, series in errors.items():
        assert series[0] > series[1] > series[2], (name, series)
        assert series[2] < 1e-3, (name, series)


def test_contact_and_shell_mesh_areas_match_their_truth(contact, tmp_path):
    shell = load_truth(generate_specimen(SpecimenParams.create("sphere-shell", faces=8000), tmp_path))
    for truth, name, key in [
        (contact, "surface_a", "surface_a_area"),
        (contact, "surface_b", "surface_b_area"),
        (shell, "cartilage", "cartilage_area"),
        (shell, "bone", "bone_area"),
    ]:
        assert trimesh.load(truth.path(name), process=False).area == pytest.approx(truth[key], rel=5e-4)


@pytest.mark.parametrize("specimen", ["clean_layer", "contact"])
def test_clean_scans_are_irregular_independent_single_patches_facing_out(specimen, request):
    truth = request.getfixturevalue(specimen)
    spacings = []
    for name in truth.model.surface_names:
        mesh = trimesh.load(truth.path(name), process=False)
        assert components(mesh) == 1 and len(boundary_loops(mesh)) == 1
        assert np.unique(np.sort(mesh.edges, axis=1), axis=0, return_counts=True)[1].max() == 2  # manifold
        # Winding agrees with the analytic normals (out of the tissue) on every face.
        _, _, foot = cartpipe.apps.synth.geometry.closest_parameters(truth.model.surface(name), mesh.triangles_center)
        assert np.min(np.sum(mesh.face_normals * foot.normals, axis=1)) > 0.99
        valence = np.bincount(mesh.edges_unique.ravel())
        interior = np.setdiff1d(np.arange(len(mesh.vertices)), boundary_loops(mesh)[0])
        assert 0.25 < np.mean(valence[interior] != 6) < 0.6  # not a regular grid
        assert np.degrees(mesh.face_angles.min()) > 5
        spacings.append(truth.document["meshes"][name]["mean_spacing_mm"])
    assert abs(spacings[0] / spacings[1] - 1) > 0.03  # different vertex spacing on each scan


def test_cartilage_normals_point_away_from_bone(clean_layer):
    cartilage = trimesh.load(clean_layer.path("cartilage"), process=False)
    bone_distance = clean_layer.distance_to_true_surface(cartilage.triangles_center, "bone")
    assert bone_distance.min() > 0.04  # the whole cartilage lies on the bone's normal side
    # Bone seen from cartilage lies behind: moving along the face normal increases the distance.
    ahead = clean_layer.distance_to_true_surface(cartilage.triangles_center + 0.01 * cartilage.face_normals, "bone")
    assert np.all(ahead > bone_distance)


def test_scan_artifacts_are_present_and_sized_as_asked(scan_layer):
    facts = scan_layer.document["meshes"]
    bone, cartilage = (trimesh.load(scan_layer.path(n), process=False) for n in ("bone", "cartilage"))
    for mesh, name in ((bone, "bone"), (cartilage, "cartilage")):
        assert components(mesh) == 1 + SCAN_ARTIFACTS["fragments"]
        surface = surface_part(mesh, facts[name])
        loops = sorted(boundary_loops(surface), key=len, reverse=True)
        assert len(loops) == 1 + SCAN_ARTIFACTS["holes"]
        rim, holes = mesh.vertices[loops[0]], [mesh.vertices[loop] for loop in loops[1:]]
        for hole in holes:
            size = np.max(np.linalg.norm(hole[:, None] - hole[None], axis=2))
            assert 0.9 < size < 3.2  # 2 x semi-axis within the 0.5-1.5 mm range
            assert np.min(np.linalg.norm(hole[:, None] - rim[None], axis=2)) > 1.5  # away from the rim

    # Noise: bone vertices scatter about the true bone with the asked SD.
    used = np.unique(bone.faces[: facts["bone"]["surface_faces"]])
    offsets = scan_layer.distance_to_true_surface(bone.vertices[used], "bone")
    assert np.std(offsets) == pytest.approx(SCAN_ARTIFACTS["noise_mm"], rel=0.1)
    assert abs(np.mean(offsets)) < 1e-3

    # Overhang: the bone scan reaches ~1.5 mm past the cartilage rim, with no thickness there.
    bone_rim = bone.vertices[sorted(boundary_loops(surface_part(bone, facts["bone"])), key=len)[-1]]
    model = scan_layer.model
    phi = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    r = model.region.radius(phi)
    true_rim = model.bone.evaluate(
        model.region.center[0] + r * np.cos(phi), model.region.center[1] + r * np.sin(phi)
    ).points
    overhang = np.min(np.linalg.norm(bone_rim[:, None] - true_rim[None], axis=2), axis=1)
    assert np.median(overhang) == pytest.approx(SCAN_ARTIFACTS["overhang_mm"], rel=0.05)
    assert np.all(np.isnan(scan_layer.thickness_at(bone_rim)))

    # Tissue: the cartilage rim stands rim thickness + tissue off the bone.
    cartilage_rim = cartilage.vertices[sorted(boundary_loops(surface_part(cartilage, facts["cartilage"])), key=len)[-1]]
    lifted = scan_layer.distance_to_true_surface(cartilage_rim, "bone")
    assert np.median(lifted) == pytest.approx(0.05 + SCAN_ARTIFACTS["tissue_mm"], abs=0.02)

    # Fragments float clear of the scanned surface.
    loose = np.setdiff1d(np.arange(len(cartilage.vertices)), cartilage.faces[: facts["cartilage"]["surface_faces"]])
    assert np.min(np.abs(scan_layer.distance_to_true_surface(cartilage.vertices[loose], "cartilage"))) > 0.1


def test_thickness_at_is_the_exact_field_along_the_bone_normal(clean_layer):
    bone = trimesh.load(clean_layer.path("bone"), process=False)
    thickness = clean_layer.thickness_at(bone.vertices)
    assert np.all(np.isfinite(thickness))  # float32 rim vertices still count as inside
    assert thickness.min() == pytest.approx(clean_layer["thickness_min"], abs=1e-5)  # rim vertices
    assert clean_layer["thickness_max"] - 0.05 < thickness.max() <= clean_layer["thickness_max"]
    _, _, foot = cartpipe.apps.synth.geometry.closest_parameters(clean_layer.model.bone, bone.vertices)
    tips = foot.points + thickness[:, None] * foot.normals
    assert np.max(np.abs(clean_layer.distance_to_true_surface(tips, "cartilage"))) < 1e-9
    with pytest.raises(UserError):
        clean_layer.gap_at(bone.vertices)


@pytest.mark.parametrize("specimen", ["clean_layer", "contact"])
def test_distance_to_true_surface_recovers_known_offsets(specimen, request):
    truth = request.getfixturevalue(specimen)
    rng = np.random.default_rng(0)
    for scan in truth.model.scan_surfaces():
        p, q, _ = polar_quadrature(scan.domain, 10)
        sample = scan.surface.evaluate(p, q)
        offsets = rng.uniform(-0.5, 0.5, len(p))
        distance = truth.distance_to_true_surface(sample.points + offsets[:, None] * sample.normals, scan.name)
        np.testing.assert_allclose(distance, offsets, atol=1e-10)
    with pytest.raises(UserError):
        truth.distance_to_true_surface(np.zeros((1, 3)), "meniscus")


# --- files, CLI and committed specimens ----------------------------------------------------


def test_cli_writes_binary_ply_and_a_complete_truth_json(tmp_path, capsys):
    assert synth_cli("contact", "--out", tmp_path, "--faces", 3000, "--seed", 9, "--holes", 1, "--tilt-deg", 4) == 0
    assert capsys.readouterr().out.strip() == str(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["surface_a.ply", "surface_b.ply", "truth.json"]
    for ply in tmp_path.glob("*.ply"):
        assert ply.read_bytes()[:40].startswith(b"ply\nformat binary_little_endian 1.0\n")
    document = json.loads((tmp_path / "truth.json").read_text())
    assert document["schema"] == "cartpipe.synth.truth/1" and document["kind"] == "contact"
    assert document["cartpipe_version"] == cartpipe.__version__
    params = SpecimenParams.from_dict(document["params"])
    assert (params.scan.seed, params.scan.holes, params.geometry.tilt_deg) == (9, 1, 4.0)
    rows = [document["truth"][k] for k in document["truth"] if k != "contact_table"]
    rows += [cell for row in document["truth"]["contact_table"] for cell in row.values()]
    assert all(set(cell) == {"value", "unit"} and np.isfinite(cell["value"]) for cell in rows)
    assert document["quadrature"]["estimated_relative_error"] < 1e-5
    assert {k for k in document["truth"]} >= {"contact_area", "contact_fraction", "max_overlap_depth", "surface_a_area"}


@pytest.mark.parametrize(
    "argv",
    [
        ["layer", "--faces", "-5"],
        ["layer", "--noise", "-0.1"],
        ["layer", "--holes", "-1"],
        ["layer", "--tilt-deg", "3"],
        ["contact", "--overhang", "1"],
        ["contact", "--offset-mm", "3"],
        ["layer", "--thickness-mm", "0.01"],
        ["layer", "--faces", "500", "--holes", "20"],
    ],
)
def test_cli_rejects_invalid_options_with_a_user_error(argv, tmp_path):
    with pytest.raises(UserError):
        synth_cli(*argv, "--out", tmp_path)


def test_generation_is_deterministic_per_seed(tmp_path):
    folders = []
    for index, seed in enumerate((4, 4, 5)):
        params = SpecimenParams.create("layer", faces=2000, seed=seed, **SCAN_ARTIFACTS)
        folders.append(generate_specimen(params, tmp_path / str(index)))
    same, other = ((folders[0] / "bone.ply").read_bytes() == (f / "bone.ply").read_bytes() for f in folders[1:])
    assert same and not other


@pytest.mark.parametrize("folder", ["layer-clean", "layer-scan", "contact"])
def test_committed_specimens_load_and_their_truth_is_current(folder):
    truth = load_truth(COMMITTED / folder)
    model = build_model(truth.params)
    recomputed, _ = model.truth_sections(truth.document["quadrature"]["resolution"])
    for name, cell in recomputed.items():
        if name != "contact_table":
            assert truth[name] == pytest.approx(cell["value"], rel=1e-9), name
    for name, facts in truth.document["meshes"].items():
        assert len(trimesh.load(truth.path(name), process=False).faces) == facts["faces"]
    artifacts = dataclasses.asdict(truth.params.scan)
    if folder == "layer-scan":
        assert all(artifacts[k] > 0 for k in ("noise_mm", "holes", "fragments", "overhang_mm", "tissue_mm"))


def test_committed_specimens_stay_small():
    assert sum(f.stat().st_size for f in COMMITTED.rglob("*") if f.is_file()) < 5e6


@pytest.mark.parametrize("module", [cartpipe.apps.synth.geometry, cartpipe.apps.synth.meshing, cartpipe.apps.synth.specimens])
def test_docstring_examples_run(module):
    assert doctest.testmod(module, optionflags=doctest.ELLIPSIS).failed == 0
