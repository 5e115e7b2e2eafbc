"""Surfaces in several parts (two tibial plateaus) and implausible inputs, through the default pipelines.

References are computed here, not by the pipeline's multi-part path: the files are split
into their connected parts with scipy, paired by nearest centroid, and each pair is run
through the single-part path of the same pipeline (itself checked against analytic truth
in test_volume_accuracy.py); the multi-part run must give each pair's figures and their totals.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from cartpipe.apps.synth import SpecimenParams, generate_specimen
from tests.conftest import REPO

VOLUME = REPO / "pipelines" / "volume.yaml"
THICKNESS = REPO / "pipelines" / "thickness.yaml"
MULTIPART = REPO / "pipelines" / "thickness-multipart.yaml"
TIBIA = ("lenhart2015-R-tibia-cartilage.stl", "lenhart2015-R-tibia-subchondral-bone.stl")


def split_parts(tm):
    """The vertex-connected parts of a mesh, by scipy, largest area first."""
    faces = np.asarray(tm.faces)
    n = len(tm.vertices)
    graph = coo_matrix((np.ones(2 * len(faces)), (np.r_[faces[:, 0], faces[:, 1]], np.r_[faces[:, 1], faces[:, 2]])),
                       shape=(n, n))
    _, label = connected_components(graph, directed=False)
    face_label = label[faces[:, 0]]
    parts = []
    for k in np.unique(face_label):
        used = np.unique(faces[face_label == k])
        index = np.full(n, -1)
        index[used] = np.arange(len(used))
        parts.append(trimesh.Trimesh(np.asarray(tm.vertices)[used], index[faces[face_label == k]], process=False))
    return sorted(parts, key=lambda m: -m.area)


def paired_files(folder, cartilage_path, bone_path, scale=1.0):
    """Split both files into parts, pair each cartilage part with the nearest bone part, write each pair (mm)."""
    # processed: an STL stores every triangle's corners apart; trimesh merges them
    cartilage = trimesh.load(cartilage_path)
    bone = trimesh.load(bone_path)
    cartilage.apply_scale(scale), bone.apply_scale(scale)
    bone_parts = split_parts(bone)
    pairs = []
    for i, part in enumerate(split_parts(cartilage)):
        partner = min(bone_parts, key=lambda b: np.linalg.norm(b.vertices.mean(0) - part.vertices.mean(0)))
        paths = folder / f"pair{i + 1}_cartilage.ply", folder / f"pair{i + 1}_bone.ply"
        part.export(paths[0]), partner.export(paths[1])
        pairs.append(paths)
    return pairs


def volume_parts(document):
    return next(s["report"]["parts"] for s in document["steps"] if s["kernel"] == "volume")


def assert_thickness_is_the_union_of(document, single):
    """The map of the multi-part run holds every pair's rays, and its mean is theirs over the rays that hit."""
    parts = next(s["report"]["parts"] for s in document["steps"] if s["kernel"] == "thickness_stats")
    assert [parts[str(i + 1)]["mean"] for i in range(len(single))] == pytest.approx(
        [r["thickness_mean"]["value"] for r in single], rel=1e-6)
    results = document["results"]
    rays = [r["thickness_rays"]["value"] for r in single]
    hits = [n * (1 - r["thickness_miss_fraction"]["value"] / 100) for r, n in zip(single, rays)]
    assert results["thickness_rays"]["value"] == sum(rays)
    weighted = sum(r["thickness_mean"]["value"] * n for r, n in zip(single, hits)) / sum(hits)
    assert results["thickness_mean"]["value"] == pytest.approx(weighted, rel=1e-6)


def joined_file(path, *meshes):
    trimesh.util.concatenate(list(meshes)).export(path)


# synthetic: two layers side by side, as one scan each --------------------------------------
@pytest.fixture(scope="module")
def two_layers(tmp_path_factory):
    """Two synthetic layers 80 mm apart, each scan one file of two parts; bone parts in the other order."""
    folder = tmp_path_factory.mktemp("two_layers")
    specimens = []
    for seed, shift in ((1, 0.0), (2, 80.0)):
        params = SpecimenParams.create("layer", faces=6000, seed=seed, fragments=2, overhang_mm=1.0)
        specimen = generate_specimen(params, folder / f"seed{seed}")
        specimens.append((specimen, shift))
    meshes = {name: [trimesh.load(s / f"{name}.ply", process=False).apply_translation([shift, 0, 0])
                     for s, shift in specimens] for name in ("cartilage", "bone")}
    joined_file(folder / "cartilage.ply", *meshes["cartilage"])
    joined_file(folder / "bone.ply", *meshes["bone"][::-1])
    return folder, [s for s, _ in specimens]


def test_two_layers_are_measured_pair_by_pair_with_totals(cli, two_layers, tmp_path):
    folder, _ = two_layers
    document = cli("run", VOLUME, folder / "cartilage.ply", folder / "bone.ply", "--json", check_json=True)
    parts = volume_parts(document)
    assert len(parts) == 2
    references = []
    for cartilage, bone in paired_files(tmp_path, folder / "cartilage.ply", folder / "bone.ply")[:2]:
        references.append(cli("run", VOLUME, cartilage, bone, "--json", check_json=True)["results"])
    # the reference pairs come largest cartilage first, like pair_parts numbers them
    for row, reference in zip(parts, references):
        assert row["volume_mm3"] == pytest.approx(reference["volume"]["value"], rel=1e-9)
        assert row["cartilage_area_mm2"] == pytest.approx(reference["cartilage_area"]["value"], rel=1e-9)
        assert row["mean_thickness_mm"] == pytest.approx(reference["mean_thickness"]["value"], rel=1e-9)
    results = document["results"]
    assert results["volume"]["value"] == pytest.approx(sum(r["volume_mm3"] for r in parts), rel=1e-12)
    assert results["cartilage_area"]["value"] == pytest.approx(sum(r["cartilage_area_mm2"] for r in parts), rel=1e-12)
    total_thickness = 2 * results["volume"]["value"] / (results["cartilage_area"]["value"]
                                                        + results["bone_area"]["value"])
    assert results["mean_thickness"]["value"] == pytest.approx(total_thickness, rel=1e-12)


def test_two_layers_thickness_map_covers_both_parts(cli, two_layers):
    folder, specimens = two_layers
    document = cli("run", THICKNESS, folder / "cartilage.ply", folder / "bone.ply", "--json", check_json=True)
    single = [cli("run", THICKNESS, s / "cartilage.ply", s / "bone.ply", "--json", check_json=True)["results"]
              for s in specimens]
    assert_thickness_is_the_union_of(document, single)


def test_a_cartilage_part_without_its_bone_is_named_and_the_rest_measured(cli, two_layers, tmp_path):
    folder, specimens = two_layers
    document = cli("run", VOLUME, folder / "cartilage.ply", specimens[0] / "bone.ply", "--json", check_json=True)
    named = [w for w in document["warnings"] if "has no part of bone under it" in w]
    assert len(named) == 1 and "registration" not in named[0] and "cartilage part" in named[0]
    alone = cli("run", VOLUME, specimens[0] / "cartilage.ply", specimens[0] / "bone.ply", "--json", check_json=True)
    assert document["results"]["volume"]["value"] == pytest.approx(alone["results"]["volume"]["value"], rel=1e-9)


# plausibility through the pipelines -----------------------------------------------------------
def test_implausible_inputs_stop_the_volume_pipeline_with_what_is_wrong(cli, two_layers, tmp_path):
    _, specimens = two_layers
    cartilage, bone = specimens[0] / "cartilage.ply", specimens[0] / "bone.ply"
    same = cli("run", VOLUME, cartilage, cartilage)
    assert same.returncode == 2 and "are the same surface" in same.stderr
    layer = trimesh.load(cartilage, process=False)
    pushed = tmp_path / "pushed.ply"
    trimesh.Trimesh(layer.vertices - 1.5 * layer.vertex_normals, layer.faces, process=False).export(pushed)
    crossing = cli("run", VOLUME, pushed, bone)
    assert crossing.returncode == 2 and "interpenetrate" in crossing.stderr
    for scale, units_word in ((1e-3, "metres"), (0.1, "centimetres")):
        scaled = []
        for name, path in (("cartilage", cartilage), ("bone", bone)):
            mesh = trimesh.load(path, process=False)
            # a stray vertex and a speck 1 m away (in file units) do not hide the surface's size
            vertices = np.vstack([mesh.vertices * scale, mesh.vertices.mean(0) * scale + [1000 * scale, 0, 0]])
            speck = vertices[-1] + np.array([[0, 0, 0], [0.5, 0, 0], [0, 0.5, 0]]) * scale
            target = tmp_path / f"{name}_{scale}.ply"
            trimesh.Trimesh(np.vstack([vertices, speck]),
                            np.vstack([mesh.faces, len(vertices) + np.array([[0, 1, 2]])]), process=False).export(target)
            scaled.append(target)
        refused = cli("run", VOLUME, *scaled)
        assert refused.returncode == 2 and units_word in refused.stderr, refused.stderr
        right = "m" if scale == 1e-3 else "cm"
        document = cli("run", VOLUME, *scaled, "--set", f"units={right}", "--json", check_json=True)
        reference = cli("run", VOLUME, cartilage, bone, "--json", check_json=True)
        assert document["results"]["volume"]["value"] == pytest.approx(reference["results"]["volume"]["value"],
                                                                       rel=1e-6)


# real data: the Lenhart tibia's two plateaus ----------------------------------------------------
@pytest.mark.parametrize("d0_mm", [2.0, 4.0])
def test_two_plateau_tibia_volume_per_plateau_equals_each_plateau_alone(cli, real_data, tmp_path, d0_mm):
    knee = real_data / "knee-lenhart2015"
    cartilage, bone = knee / TIBIA[0], knee / TIBIA[1]
    document = cli("run", VOLUME, cartilage, bone, "--set", "units=m", "--set", f"d0_mm={d0_mm}", "--json",
                   check_json=True)
    assert not any("registration" in w or "no part" in w for w in document["warnings"])
    parts = volume_parts(document)
    pairs = paired_files(tmp_path, cartilage, bone, scale=1000.0)
    assert len(parts) == len(pairs) == 2
    for row, (part_cartilage, part_bone) in zip(parts, pairs):
        alone = cli("run", VOLUME, part_cartilage, part_bone, "--set", f"d0_mm={d0_mm}", "--json",
                    check_json=True)["results"]
        assert row["volume_mm3"] == pytest.approx(alone["volume"]["value"], rel=1e-6)
        assert row["cartilage_area_mm2"] == pytest.approx(alone["cartilage_area"]["value"], rel=1e-6)
        assert row["bone_area_mm2"] == pytest.approx(alone["bone_area"]["value"], rel=1e-6)
        # an anatomical plateau: hundreds of mm^3, 0.5-3 mm mean thickness
        assert 200 < row["volume_mm3"] < 3000 and 0.5 < row["mean_thickness_mm"] < 3.0
    assert document["results"]["volume"]["value"] == pytest.approx(sum(r["volume_mm3"] for r in parts), rel=1e-12)


def test_two_plateau_tibia_thickness_map_covers_both_plateaus(cli, real_data, tmp_path):
    knee = real_data / "knee-lenhart2015"
    document = cli("run", THICKNESS, knee / TIBIA[0], knee / TIBIA[1], "--set", "units=m", "--json",
                   check_json=True)
    single = [cli("run", THICKNESS, c, b, "--json", check_json=True)["results"]
              for c, b in paired_files(tmp_path, knee / TIBIA[0], knee / TIBIA[1], scale=1000.0)]
    assert_thickness_is_the_union_of(document, single)


def test_real_tibia_in_metres_with_a_far_speck_and_as_both_inputs_is_refused(cli, real_data, tmp_path):
    knee = real_data / "knee-lenhart2015"
    mesh = trimesh.load(knee / TIBIA[0])
    speck = mesh.vertices.mean(0) + [1.0, 0, 0] + np.array([[0, 0, 0], [1e-3, 0, 0], [0, 1e-3, 0]])
    target = tmp_path / "tibia_speck.stl"
    trimesh.Trimesh(np.vstack([mesh.vertices, speck]), np.vstack([mesh.faces, len(mesh.vertices) + np.array([[0, 1, 2]])]),
                    process=False).export(target)
    refused = cli("run", VOLUME, target, knee / TIBIA[1])
    assert refused.returncode == 2 and "looks like it is in metres" in refused.stderr
    same = cli("run", VOLUME, knee / TIBIA[0], knee / TIBIA[0], "--set", "units=m")
    assert same.returncode == 2 and "are the same surface" in same.stderr


def test_the_terminal_table_lists_each_pair(cli, two_layers):
    folder, _ = two_layers
    shown = cli("run", VOLUME, folder / "cartilage.ply", folder / "bone.ply", "--quiet")
    assert shown.returncode == 0, shown.stderr
    lines = shown.stdout.splitlines()
    start = lines.index("  per pair of parts (volume):")
    assert lines[start + 1].startswith("    pair 1, volume_mm3 ") and lines[start + 2].startswith("    pair 2, ")


def test_thickness_multipart_reports_each_plateau_over_one_closed_tibia(cli, real_data, tmp_path):
    # One closed bone under two cartilage plateaus: the rays tell the plateaus apart (the shipped
    # pipeline reported the pooled statistics only).
    knee = real_data / "knee-lenhart2015"
    document = cli("run", MULTIPART, knee / "lenhart2015-R-tibia-cartilage.stl",
                   knee / "lenhart2015-R-tibia-bone.stl", "--set", "units=m", "--out", tmp_path / "out", "--json",
                   check_json=True)
    results = document["results"]
    parts = next(s for s in document["steps"] if s["kernel"] == "thickness_stats")["report"]["parts"]
    assert sorted(parts) == ["1", "2"]
    valid = round(results["thickness_rays"]["value"] * (1 - results["thickness_miss_fraction"]["value"] / 100))
    assert parts["1"]["n_valid"] + parts["2"]["n_valid"] == valid
    assert parts["1"]["median"] == pytest.approx(1.754, abs=0.01) and parts["2"]["median"] == pytest.approx(1.224, abs=0.01)


def test_thickness_multipart_drops_debris(cli):
    # The bundled scan has loose fragments: one bone fragment facing away stopped the run (exit 2).
    document = cli("run", MULTIPART, REPO / "data" / "synthetic" / "layer-scan", "--json",
                   check_json=True)
    assert document["results"]["thickness_miss_fraction"]["value"] < 1.0
