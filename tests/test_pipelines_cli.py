"""Built-in pipelines by name: `cartpipe pipelines`, `run NAME`, `run NAME --help`, from any folder."""

from __future__ import annotations

import json

import yaml

from cartpipe.catalog import builtin_pipelines
from tests.conftest import REPO, SYNTHETIC

SCAN = SYNTHETIC / "layer-scan"


def test_builtin_pipelines_are_the_pipelines_folder():
    found = builtin_pipelines()
    assert sorted(found) == sorted(p.stem for p in (REPO / "pipelines").glob("*.yaml"))
    for name, path in found.items():
        assert yaml.safe_load(path.read_text())["name"] == name  # the name a user types is the pipeline's name


def test_list_one_line_each(cli, tmp_path):
    completed = cli("pipelines", cwd=tmp_path)
    assert completed.returncode == 0, completed.stderr
    lines = completed.stdout.splitlines()
    listed = [line.split()[0] for line in lines[: len(builtin_pipelines())]]
    assert listed == list(builtin_pipelines())
    volume = lines[listed.index("volume")]
    assert volume.split()[1:3] == ["cartilage", "bone"] and "Cartilage volume" in volume


def test_show_and_copy(cli, tmp_path):
    shown = cli("pipelines", "show", "volume", cwd=tmp_path)
    assert shown.returncode == 0 and shown.stdout == (REPO / "pipelines" / "volume.yaml").read_text()
    copied = cli("pipelines", "copy", "volume", "mine", cwd=tmp_path)
    assert copied.returncode == 0, copied.stderr
    assert (tmp_path / "mine" / "volume.yaml").read_text() == shown.stdout
    again = cli("pipelines", "copy", "volume.yaml", "mine", cwd=tmp_path)
    assert again.returncode == 2 and "already exists (pass --force" in again.stderr
    assert cli("pipelines", "copy", "volume", "mine", "--force", cwd=tmp_path).returncode == 0
    unknown = cli("pipelines", "show", "thicknes", cwd=tmp_path)
    assert unknown.returncode == 2 and "did you mean 'thickness'" in unknown.stderr


def test_run_by_name_from_an_empty_folder(cli, tmp_path):
    by_name = cli("run", "volume", SCAN, "--json", cwd=tmp_path, check_json=True)
    by_path = cli("run", REPO / "pipelines" / "volume.yaml", SCAN, "--json", check_json=True)
    assert by_name["results"] == by_path["results"]
    assert by_name["pipeline"]["sha256"] == by_path["pipeline"]["sha256"]
    with_suffix = cli("run", "area.yaml", SCAN / "bone.ply", "--json", cwd=tmp_path, check_json=True)
    assert with_suffix["pipeline"]["path"] == str(REPO / "pipelines" / "area.yaml")


def test_a_file_wins_over_a_builtin_name(cli, tmp_path):
    (tmp_path / "volume").write_text((REPO / "pipelines" / "area.yaml").read_text())
    document = cli("run", "volume", SYNTHETIC / "layer-scan" / "bone.ply", "--json", cwd=tmp_path, check_json=True)
    assert document["pipeline"]["name"] == "area"


def test_missing_path_and_unknown_name(cli, tmp_path):
    missing = cli("run", "pipelines/volume.yaml", SCAN, cwd=tmp_path)
    assert missing.returncode == 2
    assert "no such pipeline file: pipelines/volume.yaml (to run the built-in one, write just `volume`" in missing.stderr
    unknown = cli("run", "volum", SCAN, cwd=tmp_path)
    assert unknown.returncode == 2 and "did you mean 'volume'" in unknown.stderr and "built-in pipelines: area" in unknown.stderr
    nothing = cli("run", cwd=tmp_path)
    assert nothing.returncode == 2 and "give a pipeline" in nothing.stderr


def test_run_pipeline_help_lists_inputs_and_params(cli, tmp_path):
    completed = cli("run", "volume", "--help", cwd=tmp_path)
    assert completed.returncode == 0, completed.stderr
    text = completed.stdout
    assert text.startswith("usage: cartpipe run volume CARTILAGE BONE")
    assert "cartilage  (glob *cart*)" in text and "bone  (glob *bone*)" in text
    # unit, type and range come from the kernel parameter the pipeline param is passed to
    assert "d0_mm  (float, default 2.0, unit mm, > 0)" in text
    assert "maximum cartilage thickness at the border" in text
    assert "wall_angle_deg  (float, default 45.0, unit deg, > 0, <= 90)" in text
    assert "units  (str, default 'mm', one of mm, m)" in text
    assert "volume [mm^3]" in text and "--json" in text
    plain = cli("run", "--help", cwd=tmp_path)
    assert plain.returncode == 0 and "usage: cartpipe run" in plain.stdout


def test_validate_and_batch_by_name(cli, tmp_path):
    validated = cli("validate", "thickness", cwd=tmp_path)
    assert validated.returncode == 0 and ": ok (" in validated.stdout
    specimens = tmp_path / "specimens" / "a"
    specimens.mkdir(parents=True)
    (specimens / "bone.ply").write_bytes((SCAN / "bone.ply").read_bytes())
    completed = cli("batch", "area", tmp_path / "specimens", "--out", tmp_path / "out", "-j", "1", cwd=tmp_path)
    assert completed.returncode == 0, completed.stderr
    document = json.loads((tmp_path / "out" / "a" / "results.json").read_text())
    assert document["pipeline"]["path"] == str(REPO / "pipelines" / "area.yaml")
