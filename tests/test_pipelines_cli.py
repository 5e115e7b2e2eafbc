"""Built-in pipelines by name: `cartpipe pipelines`, `run NAME`, `run NAME --help`, from any folder."""

from __future__ import annotations

import json

import pytest
import yaml

from cartpipe.catalog import builtin_pipelines
from tests.conftest import REPO, SYNTHETIC, run_cli

SCAN = SYNTHETIC / "layer-scan"


def cli_in(folder, *args, **kwargs):
    """The CLI of this checkout run from another folder (there, `python -m` would import an installed cartpipe)."""
    return run_cli(*args, cwd=folder, env_extra={"PYTHONPATH": str(REPO)}, **kwargs)


def test_builtin_pipelines_are_the_pipelines_folder():
    found = builtin_pipelines()
    assert sorted(found) == sorted(p.stem for p in (REPO / "pipelines").glob("*.yaml"))
    for name, path in found.items():
        assert yaml.safe_load(path.read_text())["name"] == name  # the name a user types is the pipeline's name


def test_list_one_line_each(tmp_path):
    completed = cli_in(tmp_path, "pipelines")
    assert completed.returncode == 0, completed.stderr
    lines = completed.stdout.splitlines()
    listed = [line.split()[0] for line in lines[: len(builtin_pipelines())]]
    assert listed == list(builtin_pipelines())
    volume = lines[listed.index("volume")]
    assert volume.split()[1:3] == ["cartilage", "bone"] and "Cartilage volume" in volume


def test_show_and_copy(tmp_path):
    shown = cli_in(tmp_path, "pipelines", "show", "volume")
    assert shown.returncode == 0 and shown.stdout == (REPO / "pipelines" / "volume.yaml").read_text()
    copied = cli_in(tmp_path, "pipelines", "copy", "volume", "mine")
    assert copied.returncode == 0, copied.stderr
    assert (tmp_path / "mine" / "volume.yaml").read_text() == shown.stdout
    again = cli_in(tmp_path, "pipelines", "copy", "volume.yaml", "mine")
    assert again.returncode == 2 and "already exists (pass --force" in again.stderr
    assert cli_in(tmp_path, "pipelines", "copy", "volume", "mine", "--force").returncode == 0
    unknown = cli_in(tmp_path, "pipelines", "show", "thicknes")
    assert unknown.returncode == 2 and "did you mean 'thickness'" in unknown.stderr


def test_run_by_name_from_an_empty_folder(tmp_path):
    by_name = cli_in(tmp_path, "run", "volume", SCAN, "--json", check_json=True)
    by_path = run_cli("run", REPO / "pipelines" / "volume.yaml", SCAN, "--json", check_json=True)
    assert by_name["results"] == by_path["results"]
    assert by_name["pipeline"]["sha256"] == by_path["pipeline"]["sha256"]
    with_suffix = cli_in(tmp_path, "run", "area.yaml", SCAN / "bone.ply", "--json", check_json=True)
    assert with_suffix["pipeline"]["path"] == str(REPO / "pipelines" / "area.yaml")


def test_a_file_wins_over_a_builtin_name(tmp_path):
    (tmp_path / "volume").write_text((REPO / "pipelines" / "area.yaml").read_text())
    document = cli_in(tmp_path, "run", "volume", SYNTHETIC / "layer-scan" / "bone.ply", "--json", check_json=True)
    assert document["pipeline"]["name"] == "area"


def test_missing_path_and_unknown_name(tmp_path):
    missing = cli_in(tmp_path, "run", "pipelines/volume.yaml", SCAN)
    assert missing.returncode == 2
    assert "no such pipeline file: pipelines/volume.yaml (to run the built-in one, write just `volume`" in missing.stderr
    unknown = cli_in(tmp_path, "run", "volum", SCAN)
    assert unknown.returncode == 2 and "did you mean 'volume'" in unknown.stderr and "built-in pipelines: area" in unknown.stderr
    nothing = cli_in(tmp_path, "run")
    assert nothing.returncode == 2 and "give a pipeline" in nothing.stderr


def test_run_pipeline_help_lists_inputs_and_params(tmp_path):
    completed = cli_in(tmp_path, "run", "volume", "--help")
    assert completed.returncode == 0, completed.stderr
    text = completed.stdout
    assert text.startswith("usage: cartpipe run volume CARTILAGE BONE")
    assert "cartilage  (glob *cart*)" in text and "bone  (glob *bone*)" in text
    # unit, type and range come from the kernel parameter the pipeline param is passed to
    assert "d0_mm  (float, default 2.0, unit mm, > 0)" in text
    assert "rim tissue standing more than this off the other surface is trimmed" in text
    assert "wall_angle_deg  (float, default 45.0, unit deg, > 0, <= 90)" in text
    assert "units  (str, default 'mm', one of mm, cm, in, m)" in text
    assert "volume [mm^3]" in text and "--json" in text
    plain = cli_in(tmp_path, "run", "--help")
    assert plain.returncode == 0 and "usage: cartpipe run" in plain.stdout


def test_validate_and_batch_by_name(tmp_path):
    validated = cli_in(tmp_path, "validate", "thickness")
    assert validated.returncode == 0 and ": ok (" in validated.stdout
    specimens = tmp_path / "specimens" / "a"
    specimens.mkdir(parents=True)
    (specimens / "bone.ply").write_bytes((SCAN / "bone.ply").read_bytes())
    completed = cli_in(tmp_path, "batch", "area", tmp_path / "specimens", "--out", tmp_path / "out", "-j", "1")
    assert completed.returncode == 0, completed.stderr
    document = json.loads((tmp_path / "out" / "a" / "results.json").read_text())
    assert document["pipeline"]["path"] == str(REPO / "pipelines" / "area.yaml")


def test_solid_volume_and_area_measure_every_substantial_part(tmp_path):
    # Two compartments segmented as two solids: largest_component measured one (14107 of 23290 mm^3).
    import numpy as np
    import trimesh

    spheres = [trimesh.creation.icosphere(subdivisions=4, radius=r).apply_translation([x, 0, 0])
               for r, x in ((15.0, 0.0), (13.0, 40.0))]
    trimesh.util.concatenate(spheres).export(tmp_path / "cartilage.ply")
    document = cli_in(tmp_path, "run", "solid-volume", tmp_path / "cartilage.ply", "--json", check_json=True)
    results = {name: value["value"] for name, value in document["results"].items()}
    assert results["volume"] == pytest.approx(sum(s.volume for s in spheres), rel=1e-6)  # the file's float32
    area = cli_in(tmp_path, "run", "area", tmp_path / "cartilage.ply", "--json", check_json=True)
    assert area["results"]["area"]["value"] == pytest.approx(sum(s.area for s in spheres), rel=1e-6)
    assert np.isfinite(results["area"])


def test_a_closed_cartilage_solid_in_the_scan_pipelines_is_sent_to_the_solid_ones(tmp_path, real_data):
    # The hip's femoral cartilage solid lies on the femur with half its surface: it was refused as
    # "interpenetrating" scans, with advice to raise max_behind_fraction.
    hip = real_data / "hip-libhip-m3"
    for pipeline in ("volume", "thickness"):
        completed = cli_in(tmp_path, "run", pipeline, hip / "m3_cg_jnt_rhip_fc_wo_gap.stl", hip / "m3_rfemur_mm.stl")
        assert completed.returncode == 2
        assert "closed solid" in completed.stderr and "mri-thickness.yaml" in completed.stderr


def test_copy_to_a_yaml_file_name_writes_that_file(tmp_path):
    # `copy contact mine.yaml` made a folder mine.yaml/ holding contact.yaml.
    completed = cli_in(tmp_path, "pipelines", "copy", "contact", "mine.yaml")
    assert completed.returncode == 0, completed.stderr
    assert (tmp_path / "mine.yaml").is_file()
    assert (tmp_path / "mine.yaml").read_text() == (REPO / "pipelines" / "contact.yaml").read_text()


def test_clean_keeps_both_tibial_plateaus(tmp_path, real_data):
    # It kept the largest part: the area of one plateau (1024 of 2024 mm^2), with exit 0.
    tibia = real_data / "knee-lenhart2015" / "lenhart2015-R-tibia-cartilage.stl"
    document = cli_in(tmp_path, "run", "clean", tibia, "--set", "units=m", "--out", tmp_path / "out", "--json",
                      check_json=True)
    kept = next(s for s in document["steps"] if s["kernel"] == "drop_debris")["report"]["parts_kept"]
    assert len(kept) == 2
    assert document["results"]["area_before"]["value"] == pytest.approx(sum(p["area_mm2"] for p in kept), rel=1e-12)
    assert not document["warnings"]


def test_pipelines_show_takes_a_file_as_every_pipeline_argument_does(tmp_path):
    # "no built-in pipeline 'cp1/area.yaml'", although PIPELINE is an existing file first everywhere else.
    copied = tmp_path / "mine.yaml"
    copied.write_text((REPO / "pipelines" / "area.yaml").read_text().replace("name: area", "name: mine"))
    completed = run_cli("pipelines", "show", copied)
    assert completed.returncode == 0 and completed.stdout.startswith("name: mine")
