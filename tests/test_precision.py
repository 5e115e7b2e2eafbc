"""``cartpipe precision``: the paper's tables, synthetic re-scans with known noise, bad input."""

import json

import numpy as np
import pytest

import cartpipe
from cartpipe.apps.cli import main
from cartpipe.meshio import file_sha256, read_mesh
from cartpipe.apps.precision_synth import RescanOptions, make_rescans
from cartpipe.apps.synth import load_truth
from cartpipe.kernels._support import read_targets
from cartpipe.stats.precision_stats import coverage_factor

NOISE_MM, DIGITISING_MM = 0.05, 0.02
SCANS, TARGETS = 6, 40


def precision(*args):
    return main(["precision", *map(str, args)])


def result(out, name):
    return json.loads((out / f"{name}.json").read_text())


def values(entry, scale=1.0):
    return np.array(list(entry["value"].values())) * scale


@pytest.fixture(scope="module")
def rescans(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rescans")
    make_rescans(RescanOptions(scans=SCANS, faces=3000, noise_mm=NOISE_MM, digitising_noise_mm=DIGITISING_MM,
                               targets=TARGETS, seed=7), folder)
    return folder


def scan_files(folder, name):
    return [folder / f"scan_{k:02d}" / name for k in range(1, SCANS + 1)]


# --- the paper's own numbers ------------------------------------------------------------


@pytest.mark.parametrize("label, sigma, table3", [("vertical", (33, 34, 45), [66, 68, 90]),
                                                  ("horizontal", (29, 26, 38), [58, 52, 76])])
def test_accuracy_reproduces_table_3_from_the_rms_sigmas(tmp_path, capsys, label, sigma, table3):
    assert precision("accuracy", "--sd", *sigma, "--points", 28, "--sets", 6, "--units", "um",
                     "--coverage-factor", 2, "--label", label, "--out", tmp_path) == 0
    document = result(tmp_path, f"accuracy-{label}")
    assert np.round(values(document["results"]["uncertainty"], 1000)).tolist() == table3
    assert document["results"]["uncertainty"]["unit"] == "mm"
    assert document["results"]["coverage_factor"] == {"value": 2.0, "unit": "1", "source": "given"}
    table = (tmp_path / f"accuracy-{label}.txt").read_text()
    assert table == capsys.readouterr().out.split("written:")[0]
    assert "  ".join(f"{u:.1f}" for u in table3) in table
    # Student's t instead of the rounded 2: six pooled sets of 28 points have 6 x 27 dof.
    assert precision("accuracy", "--sd", *sigma, "--points", 28, "--sets", 6, "--units", "um", "--out", tmp_path) == 0
    exact = result(tmp_path, "accuracy")["results"]
    assert exact["dof"]["value"] == 162
    assert np.allclose(values(exact["uncertainty"], 1000), np.array(sigma) * coverage_factor(162))


def test_thickness_reproduces_table_5(tmp_path):
    assert precision("thickness", "--bone-index", 11, 6, 34, "--bone-dof", 1930, "--cartilage-index", 27, 23, 58,
                     "--cartilage-dof", 1910, "--units", "um", "--coverage-factor", 2, "--out", tmp_path) == 0
    document = result(tmp_path, "thickness")["results"]
    assert np.round(values(document["thickness_index"], 1000)).tolist() == [29, 24, 67]
    assert np.round(values(document["dof"])[:2]).tolist() == [2528, 2169]
    assert values(document["dof"])[2] == pytest.approx(3081, rel=0.003)
    assert values(document["uncertainty"], 1000)[2] == pytest.approx(134, abs=1)


# --- synthetic re-scans with known noise ------------------------------------------------


def test_rescans_are_misplaced_noisy_copies_of_one_specimen(rescans, tmp_path):
    manifest = json.loads((rescans / "rescans.json").read_text())
    assert manifest["cartpipe_version"] == cartpipe.__version__ and len(manifest["scans"]) == SCANS
    _, calibrated = read_targets(rescans / "calibrated.csv")
    residuals = []
    for scan in manifest["scans"]:
        folder = rescans / scan["folder"]
        rotation, translation = np.array(scan["rotation"]), np.array(scan["translation_mm"])
        assert np.allclose(rotation @ rotation.T, np.eye(3)) and np.linalg.det(rotation) == pytest.approx(1)
        assert 0 < scan["rotation_deg"] <= 5 and np.linalg.norm(translation) > 0
        _, measured = read_targets(folder / "targets.csv")
        residuals.append(measured - (calibrated @ rotation.T + translation))
        # Undo the misplacement: the bone scan lies on the true bone with the vertex noise.
        vertices, _ = read_mesh(folder / "bone.ply")
        distance = load_truth(folder).distance_to_true_surface((vertices - translation) @ rotation, "bone")
        assert np.std(distance) == pytest.approx(NOISE_MM, rel=0.1) and abs(np.mean(distance)) < 0.01
    assert np.std(residuals) == pytest.approx(DIGITISING_MM, rel=0.05)
    assert len({s["seed"] for s in manifest["scans"]}) == SCANS
    # The same seed writes the same files.
    make_rescans(RescanOptions(scans=2, faces=3000, noise_mm=NOISE_MM, digitising_noise_mm=DIGITISING_MM,
                               targets=TARGETS, seed=7), tmp_path)
    for name in ("scan_02/targets.csv", "scan_02/bone.ply", "calibrated.csv"):
        assert (tmp_path / name).read_bytes() == (rescans / name).read_bytes()


def test_accuracy_on_rescans_recovers_t_sigma(rescans, tmp_path):
    arguments = [item for path in scan_files(rescans, "targets.csv") for item in ("--measured", path)]
    assert precision("accuracy", *arguments, "--calibrated", rescans / "calibrated.csv", "--out", tmp_path) == 0
    document = result(tmp_path, "accuracy")
    dof = SCANS * (TARGETS - 1)
    assert document["results"]["dof"]["value"] == dof
    expected = coverage_factor(dof) * DIGITISING_MM
    assert np.allclose(values(document["results"]["uncertainty"]), expected, rtol=0.10)
    for row in document["sets"]:
        assert np.abs(values(row["mean_error"])).max() < 1e-9 and row["points"] == TARGETS
    hashes = {i["path"]: i["sha256"] for i in document["inputs"]}
    assert hashes[str(rescans / "calibrated.csv")] == file_sha256(rescans / "calibrated.csv")
    assert len(hashes) == SCANS + 1


def test_accuracy_reads_coordinates_in_metres(rescans, tmp_path):
    for name in ("calibrated.csv", "scan_01/targets.csv"):
        names, points = read_targets(rescans / name)
        rows = "".join(f"{n},{x / 1000:.12g},{y / 1000:.12g},{z / 1000:.12g}\n" for n, (x, y, z) in zip(names, points))
        (tmp_path / name.replace("/", "_")).write_text(rows)
    assert precision("accuracy", "--measured", tmp_path / "scan_01_targets.csv", "--calibrated",
                     tmp_path / "calibrated.csv", "--units", "m", "--out", tmp_path / "m") == 0
    assert precision("accuracy", "--measured", rescans / "scan_01/targets.csv", "--calibrated",
                     rescans / "calibrated.csv", "--out", tmp_path / "mm") == 0
    in_metres, in_mm = (values(result(tmp_path / d, "accuracy")["results"]["sd"]) for d in ("m", "mm"))
    assert np.allclose(in_metres, in_mm, rtol=1e-6)


def test_type1_on_rescans_recovers_the_digitising_noise(rescans, tmp_path):
    sets = sorted((rescans / "type1").glob("*.csv"))
    assert precision("type1", "--sets", *sets, "--out", tmp_path) == 0
    document = result(tmp_path, "type1")
    assert document["results"]["dof"]["value"] == (TARGETS - 1) * (SCANS - 1)
    assert np.allclose(values(document["results"]["precision_index"]), DIGITISING_MM, rtol=0.15)
    assert len(document["pairs"]) == SCANS * (SCANS - 1) // 2
    # Named points pair by name: listing a set in another order changes nothing.
    lines = sets[1].read_text().splitlines()
    shuffled = tmp_path / "shuffled.csv"
    shuffled.write_text("\n".join([lines[0]] + lines[:0:-1]) + "\n")
    assert precision("type1", "--sets", sets[0], shuffled, *sets[2:], "--out", tmp_path / "shuffled") == 0
    assert result(tmp_path / "shuffled", "type1")["results"]["precision_index"] == document["results"]["precision_index"]


@pytest.fixture(scope="module")
def type2_results(rescans, tmp_path_factory):
    out = tmp_path_factory.mktemp("type2")
    for surface, method in (("bone", "ray"), ("cartilage", "ray"), ("cartilage", "closest")):
        assert precision("type2", "--scans", *scan_files(rescans, f"{surface}.ply"), "--targets",
                         *scan_files(rescans, "targets.csv"), "--method", method,
                         "--label", surface if method == "ray" else f"{surface}-{method}", "--out", out) == 0
    return out


@pytest.mark.parametrize("surface", ["bone", "cartilage"])
def test_type2_node_index_recovers_the_vertex_noise(type2_results, surface):
    document = result(type2_results, f"type2-{surface}")
    results = document["results"]
    assert results["node_precision_index"]["value"] == pytest.approx(NOISE_MM, rel=0.10)
    # The paper's index treats the tip on the other scan like a vertex; the mesh
    # interpolation makes it smoother, and the index follows the documented factor.
    g = results["node_fit"]["mean_corner_weight_square"]
    assert 0.45 < g < 0.55
    index = results["precision_index"]["value"]
    assert index["normal"] == pytest.approx(NOISE_MM * np.sqrt((1 + g) / 2), rel=0.10)
    assert np.sqrt(index["x"] ** 2 + index["y"] ** 2 + index["z"] ** 2) == pytest.approx(index["normal"], rel=0.05)
    assert len(document["pairs"]) == SCANS * (SCANS - 1) // 2 and len(document["alignments"]) == SCANS - 1
    assert all(a["target_rms_residual"]["value"] < 3 * DIGITISING_MM for a in document["alignments"])
    assert document["settings"]["method"] == "ray" and document["warnings"] == []


def test_type2_closest_points_agree_with_rays(type2_results):
    ray, closest = (result(type2_results, name)["results"] for name in ("type2-cartilage", "type2-cartilage-closest"))
    assert closest["precision_index"]["value"]["normal"] == pytest.approx(ray["precision_index"]["value"]["normal"],
                                                                          rel=0.03)
    # Closest points on a rough mesh favour its edges and vertices: the node index comes
    # out a few per cent low (docs/methods/precision.md, benchmarks/results/precision.txt).
    assert closest["node_precision_index"]["value"] == pytest.approx(NOISE_MM, rel=0.15)


def test_thickness_from_two_type2_results(type2_results, tmp_path):
    assert precision("thickness", "--bone", type2_results / "type2-bone.json", "--cartilage",
                     type2_results / "type2-cartilage.json", "--out", tmp_path) == 0
    document = result(tmp_path, "thickness")
    bone, cartilage = (result(type2_results, f"type2-{s}")["results"] for s in ("bone", "cartilage"))
    s_b, s_c = values(bone["precision_index"]), values(cartilage["precision_index"])
    nu_b, nu_c = bone["dof"]["value"], cartilage["dof"]["value"]
    s_t = values(document["results"]["thickness_index"])
    assert np.allclose(s_t, np.hypot(s_b, s_c))
    assert np.allclose(values(document["results"]["dof"]), s_t ** 4 / (s_b ** 4 / nu_b + s_c ** 4 / nu_c))
    assert [i["role"] for i in document["inputs"]] == ["bone", "cartilage"]


def test_thickness_from_one_type2_result_twice_is_refused(type2_results, tmp_path, capsys):
    # It read as sqrt(2) times one surface's index, with exit 0.
    same = type2_results / "type2-bone.json"
    assert precision("thickness", "--bone", same, "--cartilage", same, "--out", tmp_path) == 2
    assert "are the same type2 result" in capsys.readouterr().err


def test_rescans_command_writes_a_study_folder(cli, tmp_path):
    completed = cli("precision", "rescans", "--out", tmp_path, "--n", 2, "--faces", 600, "--targets", 5)
    assert completed.returncode == 0, completed.stderr
    assert "2 scans of a layer specimen" in completed.stdout
    assert {p.name for p in tmp_path.iterdir()} == {"rescans.json", "calibrated.csv", "scan_01", "scan_02", "type1"}
    assert {p.name for p in (tmp_path / "scan_02").iterdir()} == {"bone.ply", "cartilage.ply", "targets.csv",
                                                                   "pose.json", "truth.json"}
    assert len(list((tmp_path / "type1").glob("set_*.csv"))) == 2


# --- bad input --------------------------------------------------------------------------


def write_points(path, points, names=True):
    rows = [f"P{i},{x},{y},{z}" if names else f"{x},{y},{z}" for i, (x, y, z) in enumerate(points)]
    path.write_text("\n".join(rows) + "\n")
    return path


def error_of(capsys, *args):
    assert precision(*args) == 2
    return capsys.readouterr().err


def test_bad_input_is_a_user_error_naming_the_file(tmp_path, capsys, rescans):
    points = np.random.default_rng(0).uniform(0, 10, (5, 3))
    good = write_points(tmp_path / "good.csv", points)
    broken = tmp_path / "broken.csv"
    broken.write_text("name,x,y,z\nP0,1,2,3\nP1,1,2\n")
    assert "broken.csv" in error_of(capsys, "accuracy", "--measured", broken, "--calibrated", good)
    two = write_points(tmp_path / "two.csv", points[:2])
    assert "two.csv" in error_of(capsys, "accuracy", "--measured", two, "--calibrated", two)
    assert "two.csv" in error_of(capsys, "type1", "--sets", two, two)
    four, five = (write_points(tmp_path / f"{n}.csv", points[:n], names=False) for n in (4, 5))
    message = error_of(capsys, "type1", "--sets", five, four)
    assert "4.csv" in message and "5.csv" in message
    assert "--calibrated" in error_of(capsys, "accuracy", "--measured", good, "--measured", good, "--calibrated",
                                      good, "--calibrated", good, "--calibrated", good)
    assert "good.csv: not a JSON file" in error_of(capsys, "thickness", "--bone", good, "--cartilage", good)
    type1 = tmp_path / "type1.json"
    type1.write_text(json.dumps({"schema": "cartpipe.precision/1", "study": "type1"}))
    assert "type1.json: not a `cartpipe precision type2` result" in error_of(capsys, "thickness", "--bone", type1,
                                                                             "--cartilage", type1)
    assert "1 (normal), 3 (x y z) or 4" in error_of(capsys, "thickness", "--bone-index", 1, 2, "--bone-dof", 9,
                                                     "--cartilage-index", 1, 2, "--cartilage-dof", 9)
    bone = scan_files(rescans, "bone.ply")[:2]
    message = error_of(capsys, "type2", "--scans", *bone, "--max-mm", 0.001)
    assert "do not overlap" in message and "scan_01" in message and "scan_02" in message
    assert "target files for 2 scans" in error_of(capsys, "type2", "--scans", *bone, "--targets", good)


def test_type2_of_one_closed_solid_given_twice_is_zero(real_data, tmp_path):
    # The first crossing from --max-mm behind a vertex was the solid's far side where it is thinner than
    # that: two copies of the m3 hip cartilage gave a -374 um mean and a 284 um index.
    solid = real_data / "hip-libhip-m3" / "m3_cg_jnt_rhip_fc_wo_gap.stl"
    assert precision("type2", "--scans", solid, solid, "--out", tmp_path) == 0
    results = result(tmp_path, "type2")["results"]
    # Two vertices whose rays slip through a vertex of the copy are cast again beside it: 0.06 um.
    assert results["precision_index"]["value"]["normal"] < 1e-4
    assert results["node_precision_index"]["value"] < 1e-4


def test_type2_node_index_of_scans_sharing_a_triangulation_is_the_noise(real_data, tmp_path):
    """Four copies of the Lenhart patella cartilage, 30 um noise along the normals, moved and aligned by targets.

    The tips then land next to the vertices (g 0.94-1): the free fit of the squared deviations against
    g had a slope of -0.35 mm^2 there and read 16.4 um at g = 1.
    """
    import trimesh
    from scipy.spatial.transform import Rotation

    patella = trimesh.load(real_data / "knee-lenhart2015" / "lenhart2015-R-patella-cartilage.stl")
    vertices = patella.vertices * 1000.0
    normals = patella.vertex_normals
    rng = np.random.default_rng(0)
    centre = vertices.mean(axis=0)
    targets = centre + rng.uniform(-30, 30, (12, 3))
    scans, target_files = [], []
    for k in range(4):
        noisy = vertices + rng.normal(0, 0.03, len(vertices))[:, None] * normals
        rotation = Rotation.from_rotvec(rng.normal(0, 0.05, 3)).as_matrix() if k else np.eye(3)
        shift = rng.uniform(-2, 2, 3) if k else np.zeros(3)
        scans.append(tmp_path / f"scan{k + 1}.ply")
        trimesh.Trimesh((noisy - centre) @ rotation.T + centre + shift, patella.faces, process=False).export(scans[-1])
        target_files.append(tmp_path / f"targets{k + 1}.csv")
        write_points(target_files[-1], (targets - centre) @ rotation.T + centre + shift)
    assert precision("type2", "--scans", *scans, "--targets", *target_files, "--out", tmp_path) == 0
    results = result(tmp_path, "type2")["results"]
    assert results["node_fit"]["mean_corner_weight_square"] > 0.95
    assert results["node_precision_index"]["value"] == pytest.approx(0.03, rel=0.05)
    assert results["precision_index"]["value"]["normal"] == pytest.approx(0.03, rel=0.05)


def test_type2_leaves_out_the_knife_edge_rim_of_a_closed_solid(real_data, tmp_path):
    # The m4 hip cartilage against a copy with 10 um noise along the normals (true index 10/sqrt(2)):
    # three rim vertices whose faces turn by 150-156 degrees cast along no real normal (-0.46 to
    # -0.64 mm deviations) and gave 10.4 um.
    import trimesh

    solid = trimesh.load(real_data / "hip-libhip-m4-m7" / "m4" / "m4_cg_jnt_rhip_fc_wo_gap.stl")
    rng = np.random.default_rng(0)
    noisy = solid.vertices + rng.normal(0, 0.01, len(solid.vertices))[:, None] * solid.vertex_normals
    trimesh.Trimesh(noisy, solid.faces, process=False).export(tmp_path / "noisy.ply")
    solid.export(tmp_path / "solid.ply")
    assert precision("type2", "--scans", tmp_path / "solid.ply", tmp_path / "noisy.ply", "--out", tmp_path) == 0
    results = result(tmp_path, "type2")["results"]
    assert results["precision_index"]["value"]["normal"] == pytest.approx(0.01 / np.sqrt(2), rel=0.05)


def test_type1_of_sets_in_two_frames_is_refused(tmp_path, capsys):
    # Repeats digitised in one frame differ by their noise; these differ by a rigid move (6-18 mm "index").
    rng = np.random.default_rng(0)
    points = rng.uniform(0, 40, (6, 3))
    moved = points + [8.0, -5.0, 3.0]
    first, second = write_points(tmp_path / "a.csv", points), write_points(tmp_path / "b.csv", moved)
    assert precision("type1", "--sets", first, second, "--out", tmp_path) == 2
    assert "not the same points digitised in one frame" in capsys.readouterr().err
    near = write_points(tmp_path / "c.csv", points + rng.normal(0, 0.02, points.shape))
    assert precision("type1", "--sets", first, near, "--out", tmp_path) == 0
