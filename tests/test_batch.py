"""`cartpipe batch`: parallel specimens, a failing one, kill + resume, and the Dask executor."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from cartpipe.apps.synth import SpecimenParams, generate_specimen, load_truth
from tests.conftest import REPO, run_cli

AREA_PIPELINE = """\
name: shell-area
inputs:
  cartilage: {description: outer cap, glob: "cartilage.ply"}
steps:
  - load: {path: "${cartilage}"}
  - largest_component
  - %s
  - area: {as: cartilage_area}
results: [cartilage_area]
"""

COUNTING_KERNEL = textwrap.dedent('''
    import os, time
    from cartpipe import Input, Param, kernel

    @kernel("count_run", pops=[Input("mesh", keep=True)],
            params=[Param("sleep_s", float, 0.0, description="pause", unit="s", min=0)])
    def count_run(ctx, mesh, *, sleep_s):
        """Append a line to $CARTPIPE_TEST_LOG for every run (test helper)."""
        time.sleep(sleep_s)
        with open(os.environ["CARTPIPE_TEST_LOG"], "a") as log:
            log.write(f"{mesh.n_faces}\\n")
''')


@pytest.fixture(scope="module")
def specimens(tmp_path_factory):
    """Six sphere-shell specimens of different sizes, and one folder with a broken cartilage file."""
    root = tmp_path_factory.mktemp("specimens")
    for k in range(6):
        generate_specimen(SpecimenParams.create("sphere-shell", faces=1500 + 300 * k, seed=k), root / f"s{k}")
    broken = root / "s_broken"
    broken.mkdir()
    (broken / "cartilage.ply").write_text("ply\nthis file was truncated")
    return root


def write_pipeline(tmp_path, extra_step="largest_component"):
    path = tmp_path / "shell-area.yaml"
    path.write_text(AREA_PIPELINE % extra_step)
    return path


def batch(*args, env_extra=None, **kwargs):
    env = {**os.environ, **(env_extra or {})}
    return subprocess.run([sys.executable, "-m", "cartpipe", "batch", *map(str, args)], capture_output=True,
                          text=True, cwd=REPO, env=env, timeout=600, **kwargs)


def read_rows(out):
    with open(out / "results.csv") as handle:
        return {row["specimen"]: row for row in csv.DictReader(handle)}


def test_parallel_batch_with_one_broken_specimen(tmp_path, specimens):
    out = tmp_path / "out"
    completed = batch(write_pipeline(tmp_path), specimens, "--out", out, "-j", "2")
    assert completed.returncode == 3, completed.stderr
    rows = read_rows(out)
    assert len(rows) == 7
    for k in range(6):
        row = rows[f"s{k}"]
        truth = load_truth(specimens / f"s{k}")["cartilage_area"]
        assert row["status"] == "ok"
        assert float(row["cartilage_area [mm^2]"]) == pytest.approx(truth, rel=5e-3)
        document = json.loads((out / f"s{k}" / "results.json").read_text())
        assert document["results"]["cartilage_area"]["value"] == float(row["cartilage_area [mm^2]"])
    broken = rows["s_broken"]
    assert broken["status"] == "failed" and "cartilage.ply" in broken["error"] and "not a readable PLY" in broken["error"]
    assert not (out / "s_broken").exists()
    summary = json.loads((out / "summary.json").read_text())
    values = [float(rows[f"s{k}"]["cartilage_area [mm^2]"]) for k in range(6)]
    assert summary["specimens"] == {"ok": 6, "failed": 1, "skipped": 0, "pending": 0}
    assert summary["results"]["cartilage_area"]["n"] == 6
    assert summary["results"]["cartilage_area"]["mean"] == pytest.approx(sum(values) / 6)
    assert "s_broken: failed" in completed.stderr


def test_folder_that_matches_no_file_is_skipped(tmp_path, specimens):
    lonely = tmp_path / "lonely"
    (lonely / "empty_specimen").mkdir(parents=True)
    completed = batch(write_pipeline(tmp_path), lonely, "--out", tmp_path / "out")
    assert completed.returncode == 3
    row = read_rows(tmp_path / "out")["empty_specimen"]
    assert row["status"] == "skipped" and "matches no file" in row["error"]


def test_kill_and_resume_recomputes_nothing_finished(tmp_path, specimens):
    kernel_dir = tmp_path / "k"
    kernel_dir.mkdir()
    (kernel_dir / "count_run.py").write_text(COUNTING_KERNEL)
    pipeline = write_pipeline(tmp_path, "count_run: {sleep_s: 1.0}")
    out = tmp_path / "out"
    first_log, second_log = tmp_path / "first.log", tmp_path / "second.log"
    process = subprocess.Popen(
        [sys.executable, "-m", "cartpipe", "batch", str(pipeline), str(specimens), "--out", str(out), "-j", "1",
         "--kernels", str(kernel_dir)], cwd=REPO, env={**os.environ, "CARTPIPE_TEST_LOG": str(first_log)},
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(out.glob("s*/results.json"))) < 2:
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    finished = {p.parent.name for p in out.glob("s*/results.json")}
    assert 2 <= len(finished) < 6, "the kill must land in the middle of the batch"

    completed = batch(pipeline, specimens, "--out", out, "-j", "2", "--resume", "--kernels", kernel_dir,
                      env_extra={"CARTPIPE_TEST_LOG": str(second_log)})
    assert completed.returncode == 3  # the broken specimen still fails
    rows = read_rows(out)
    assert all(rows[f"s{k}"]["status"] == "ok" for k in range(6))
    for k in range(6):
        json.loads((out / f"s{k}" / "results.json").read_text())
    reran = second_log.read_text().split()
    assert len(reran) == 6 - len(finished), "resume must run exactly the unfinished specimens"
    faces = {f"s{k}": json.loads((out / f"s{k}" / "results.json").read_text())["steps"][0]["report"]["faces"]
             for k in range(6)}
    assert not {str(faces[name]) for name in finished} & set(reran), "a finished specimen ran again"
    assert not list(out.glob(".*.cartpipe-*")), "stale staging folders must be cleaned"


def test_resume_keeps_unchanged_results_and_reruns_a_changed_pipeline(tmp_path, specimens):
    out = tmp_path / "out"
    pipeline = write_pipeline(tmp_path)
    batch(pipeline, specimens, "--out", out, "-j", "1")
    result = out / "s0" / "results.json"
    first = result.stat().st_mtime_ns
    (specimens / "s0" / "cartilage.ply").touch()  # a new mtime but the same content: still up to date
    batch(pipeline, specimens, "--out", out, "-j", "1", "--resume")
    assert result.stat().st_mtime_ns == first
    pipeline.write_text(pipeline.read_text().replace("name: shell-area", "name: shell-area-v2"))
    batch(pipeline, specimens, "--out", out, "-j", "1", "--resume")
    assert result.stat().st_mtime_ns != first
    assert json.loads(result.read_text())["pipeline"]["name"] == "shell-area-v2"


def test_dask_executor_gives_the_same_table(tmp_path, specimens):
    pytest.importorskip("distributed", reason="the dask extra is not installed")
    pipeline = write_pipeline(tmp_path)
    local = batch(pipeline, specimens, "--out", tmp_path / "local", "-j", "2")
    dask = batch(pipeline, specimens, "--out", tmp_path / "dask", "-j", "2", "--executor", "dask")
    assert local.returncode == dask.returncode == 3, dask.stderr
    local_rows, dask_rows = read_rows(tmp_path / "local"), read_rows(tmp_path / "dask")
    assert local_rows.keys() == dask_rows.keys()
    for name in local_rows:
        assert local_rows[name]["status"] == dask_rows[name]["status"]
        assert local_rows[name]["cartilage_area [mm^2]"] == dask_rows[name]["cartilage_area [mm^2]"]


COUNTING_PIPELINE = """\
name: shell-area-holes
inputs:
  cartilage: {description: outer cap, glob: "cartilage.ply"}
steps:
  - load: {path: "${cartilage}"}
  - largest_component
  - fill_holes
  - area: {as: cartilage_area}
results: [cartilage_area, holes_filled]
"""


def test_batch_says_what_it_starts_writes_counts_as_integers_a_long_table_and_a_summary(tmp_path, specimens):
    import statistics

    pipeline = tmp_path / "shell-area-holes.yaml"
    pipeline.write_text(COUNTING_PIPELINE)
    out = tmp_path / "out"
    completed = batch(pipeline, specimens, "--out", out, "-j", "2", "--long-csv")
    assert completed.returncode == 3, completed.stderr
    first_line = completed.stderr.splitlines()[0]
    assert first_line.startswith(f"cartpipe batch: shell-area-holes on 7 specimens in {specimens}"), first_line
    rows = read_rows(out)
    holes = [rows[f"s{k}"]["holes_filled [count]"] for k in range(6)]
    assert all(h.isdigit() for h in holes), holes
    areas = [float(rows[f"s{k}"]["cartilage_area [mm^2]"]) for k in range(6)]

    with open(out / "results_long.csv") as handle:
        long_rows = list(csv.DictReader(handle))
    assert len(long_rows) == 7 * 2
    by_key = {(r["specimen"], r["result"]): r for r in long_rows}
    for k in range(6):
        area = by_key[f"s{k}", "cartilage_area"]
        assert (area["status"], area["unit"]) == ("ok", "mm^2") and float(area["value"]) == areas[k]
        assert by_key[f"s{k}", "holes_filled"]["value"] == holes[k]
    assert by_key["s_broken", "cartilage_area"]["status"] == "failed"
    assert by_key["s_broken", "cartilage_area"]["value"] == ""

    # The Table-6 summary on stdout, checked against the CSV values.
    lines = completed.stdout.splitlines()
    assert lines[0] == "summary over 6 of 7 specimens (mean +- SD, CoV = SD / mean)"
    area_line = next(line for line in lines if line.startswith("cartilage_area")).split()
    mean, sd = statistics.mean(areas), statistics.stdev(areas)
    assert area_line[1:3] == ["mm^2", "6"]
    assert float(area_line[3]) == pytest.approx(mean, rel=1e-3) and float(area_line[5]) == pytest.approx(sd, rel=1e-3)
    assert float(area_line[6]) == pytest.approx(min(areas), rel=1e-3)
    assert float(area_line[7]) == pytest.approx(max(areas), rel=1e-3)
    assert float(area_line[8]) == pytest.approx(100 * sd / mean, abs=0.05)
    summary = json.loads((out / "summary.json").read_text())["results"]["cartilage_area"]
    assert summary["cov"] == pytest.approx(100 * sd / mean, rel=1e-9)

    resumed = batch(pipeline, specimens, "--out", out, "-j", "2", "--resume")
    rows = read_rows(out)
    for k in range(6):
        took = json.loads((out / f"s{k}" / "results.json").read_text())["seconds_total"]
        assert took > 0 and float(rows[f"s{k}"]["seconds"]) == took
    assert "running 1" in resumed.stderr  # only the broken specimen runs again


def test_a_specimen_without_its_file_gets_advice_a_batch_can_follow(tmp_path):
    # "pass NAME=PATH" cannot be followed in a batch; a dangling link read as "no file".
    from cartpipe.bindings import bind_folder
    from cartpipe.errors import UserError
    from cartpipe.pipeline import load_pipeline

    pipeline = load_pipeline(REPO / "pipelines" / "solid-volume.yaml")
    specimen = tmp_path / "s1"
    specimen.mkdir()
    (specimen / "cartilage.stl").symlink_to(tmp_path / "gone.stl")
    with pytest.raises(UserError, match="broken symlink") as refused:
        bind_folder(pipeline, specimen, batch=True)
    assert "NAME=PATH" not in refused.value.hint and "glob" in refused.value.hint


def test_the_table_shows_each_specimens_warnings(tmp_path):
    # A swapped pair warned in its own results.json only; its row in results.csv read as a plain "ok".
    from cartpipe.batch import BatchTables, Specimen
    from cartpipe.pipeline import load_pipeline

    pipeline = load_pipeline(REPO / "pipelines" / "solid-volume.yaml")
    tables = BatchTables(tmp_path, pipeline, [Specimen("s1", tmp_path, {}), Specimen("s2", tmp_path, {})])
    result = {"volume": {"value": 1.0, "unit": "mm^3"}, "area": {"value": 2.0, "unit": "mm^2"}}
    tables.record({"specimen": "s1", "status": "ok", "error": "", "seconds": 1, "results": result,
                   "warnings": ["files swapped?", "second"]})
    tables.record({"specimen": "s2", "status": "ok", "error": "", "seconds": 1, "results": result})
    rows = list(csv.DictReader((tmp_path / "results.csv").open()))
    assert rows[0]["warnings"] == "files swapped? | second" and rows[1]["warnings"] == ""


def test_a_batch_refused_before_it_starts_leaves_no_out_folder_and_out_stays_outside_the_specimens(tmp_path):
    missing = run_cli("batch", "solid-volume", tmp_path / "nothing", "--out", tmp_path / "out")
    assert missing.returncode == 2 and not (tmp_path / "out").exists()  # an empty out/ was left behind
    specimens = tmp_path / "specimens"
    (specimens / "s1").mkdir(parents=True)
    inside = run_cli("batch", "solid-volume", specimens, "--out", specimens / "results")
    # Its results folder was read as one more specimen (and --out specimens wrote into every specimen).
    assert inside.returncode == 2 and "inside the specimens folder" in inside.stderr
    assert not (specimens / "results").exists()


def test_the_summary_gives_no_cov_for_coordinates_or_signed_changes():
    # A CoV of the contact centroid's y (119.6 % on three hips) depends on where the frame's origin is.
    from cartpipe.batch import _not_ratio, summarize
    from cartpipe.check import check
    from cartpipe.pipeline import load_pipeline
    from cartpipe.registry import default_registry

    contact = load_pipeline(REPO / "pipelines" / "contact.yaml")
    names = _not_ratio(check(contact, default_registry(()), {}))
    assert {"contact_centroid_x", "contact_centroid_y", "contact_centroid_z"} <= names
    assert "contact_area" not in names and "surface_a_area_change" in names  # denoise's change, renamed by as:
    rows = [{"status": "ok", "results": {"contact_area": {"value": v}, "contact_centroid_y": {"value": -v}}}
            for v in (1.0, 2.0)]
    summary = summarize(rows, {"contact_area": "mm^2", "contact_centroid_y": "mm"}, names)
    assert summary["contact_area"]["cov"] is not None and summary["contact_centroid_y"]["cov"] is None


def test_match_binds_files_named_otherwise_and_the_header_has_units_before_any_specimen_ran(tmp_path, specimens):
    # libhip's m3_cg_jnt_rhip_fc_wo_gap.stl never matched mri-thickness's '*cart*': every specimen was
    # skipped, and the table's header read "thickness_mean []".
    import shutil

    folder = tmp_path / "lab"
    for name in ("s0", "s1"):
        (folder / name).mkdir(parents=True)
        shutil.copy(specimens / name / "cartilage.ply", folder / name / f"{name}_fc_scan.ply")
    pipeline = write_pipeline(tmp_path)
    skipped = batch(pipeline, folder, "--out", tmp_path / "skipped", "-j", "1")
    assert skipped.returncode == 3 and "--match cartilage=" in skipped.stderr
    with open(tmp_path / "skipped" / "results.csv") as handle:
        assert "cartilage_area [mm^2]" in handle.readline()
    matched = batch(pipeline, folder, "--out", tmp_path / "matched", "-j", "1", "--match", "cartilage=*_fc_*")
    assert matched.returncode == 0, matched.stderr
    alone = run_cli("run", pipeline, f"cartilage={specimens / 's1' / 'cartilage.ply'}", "--json", "--quiet")
    assert float(read_rows(tmp_path / "matched")["s1"]["cartilage_area [mm^2]"]) == \
        pytest.approx(json.loads(alone.stdout)["results"]["cartilage_area"]["value"], rel=1e-12)
    # Resumed without the --match it was run with, every specimen was skipped and the table lost its values.
    forgot = batch(pipeline, folder, "--out", tmp_path / "matched", "-j", "1", "--resume")
    assert forgot.returncode == 2 and "--match cartilage='*_fc_*'" in forgot.stderr
    assert read_rows(tmp_path / "matched")["s1"]["status"] == "ok"
    again = batch(pipeline, folder, "--out", tmp_path / "matched", "-j", "1", "--resume", "--match", "cartilage=*_fc_*")
    assert again.returncode == 0 and "2 of 2 specimens ok" in again.stderr and "running" not in again.stderr
    wrong = batch(pipeline, folder, "--out", tmp_path / "wrong", "--match", "cartilge=*_fc_*")
    assert wrong.returncode == 2 and "one of the pipeline's inputs (cartilage)" in wrong.stderr


DYING_KERNEL = textwrap.dedent('''
    import os
    from cartpipe import Input, kernel

    @kernel("die_if_small", pops=[Input("mesh", keep=True)])
    def die_if_small(ctx, mesh):
        """End the process on the smallest specimen, as the out-of-memory killer would (test helper)."""
        if mesh.n_faces < 1700:
            os._exit(9)
''')


def test_a_worker_that_dies_fails_its_specimens_without_a_traceback(tmp_path, specimens):
    # A worker killed by the system broke the pool: the batch ended in a BrokenProcessPool traceback (exit 1).
    plugins = tmp_path / "plugins"
    plugins.mkdir()
    (plugins / "die.py").write_text(DYING_KERNEL)
    completed = batch(write_pipeline(tmp_path, "die_if_small"), specimens, "--out", tmp_path / "out", "-j", "2",
                      "--kernels", plugins)
    assert completed.returncode == 3 and "Traceback" not in completed.stderr
    rows = read_rows(tmp_path / "out")
    assert rows["s0"]["status"] == "failed" and "worker process died" in rows["s0"]["error"]
    # Only the specimen the worker died on: the one beside it and those not yet started ran again on new
    # workers (and s_broken failed with its own error).
    assert all(rows[f"s{k}"]["status"] == "ok" for k in range(1, 6))
    assert rows["s_broken"]["status"] == "failed" and "worker process died" not in rows["s_broken"]["error"]
    assert not list((tmp_path / "out").glob(".*.cartpipe-started"))
    resumed = batch(write_pipeline(tmp_path), specimens, "--out", tmp_path / "out", "-j", "1", "--resume")
    assert read_rows(tmp_path / "out")["s0"]["status"] == "ok" and resumed.returncode == 3  # s_broken stays failed


SAVING_PIPELINE = """\
name: saved-distance
inputs:
  cartilage: {description: outer cap, glob: "cartilage.ply"}
  bone: {description: inner cap, glob: "bone.ply"}
steps:
  - load: {path: "${cartilage}"}
  - load: {path: "${bone}"}
  - distance: {both: false}
  - drop
  - save: {path: cartilage_distance.ply}
  - area: {as: cartilage_area}
results: [cartilage_area]
"""


def test_batch_from_a_script_on_standard_input_and_its_saved_fields(tmp_path, specimens):
    # Spawned workers re-ran the parent's main script by its path, '<stdin>': BrokenProcessPool. And the
    # saved maps came back through trimesh's PLY reader without their fields.
    import shutil

    folder = tmp_path / "two"
    for name in ("s0", "s1"):
        shutil.copytree(specimens / name, folder / name)
    (tmp_path / "saved.yaml").write_text(SAVING_PIPELINE)
    script = (f"import cartpipe\n"
              f"b = cartpipe.batch({str(tmp_path / 'saved.yaml')!r}, {str(folder)!r}, jobs=2)\n"
              f"m = b.meshes['s1']['cartilage_distance.ply']\n"
              f"print(sorted(b.status.values()), m.vertex_attributes['distance'].shape[0] == len(m.vertices),\n"
              f"      m.vertex_attributes['closest_point'].shape[1])\n")
    completed = subprocess.run([sys.executable, "-"], input=script, capture_output=True, text=True, cwd=tmp_path,
                               timeout=300, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert completed.returncode == 0, completed.stderr[-2000:]
    assert completed.stdout.split() == ["['ok',", "'ok']", "True", "3"]


def test_match_edge_cases_hidden_folders_windows_separators_and_a_pipeline_without_results(tmp_path, specimens):
    import shutil

    from cartpipe.bindings import bind_folder
    from cartpipe.pipeline import load_pipeline

    folder = tmp_path / "lab" / "s1"
    (folder / "seg").mkdir(parents=True)
    (folder / ".old").mkdir()
    shutil.copy(specimens / "s1" / "cartilage.ply", folder / "seg" / "s1_fc.ply")
    shutil.copy(specimens / "s1" / "cartilage.ply", folder / ".old" / "s1_fc.ply")  # a backup: never an input
    pipeline = load_pipeline(write_pipeline(tmp_path))
    assert bind_folder(pipeline, folder, globs={"cartilage": "**/*_fc*"})["cartilage"].parent.name == "seg"
    assert bind_folder(pipeline, folder, globs={"cartilage": "seg\\*_fc*"})["cartilage"].name == "s1_fc.ply"
    # Without a results: list the document holds every scalar pushed: the header names them with units.
    (tmp_path / "plain.yaml").write_text((AREA_PIPELINE % "largest_component").replace("results: [cartilage_area]\n", ""))
    skipped = batch(tmp_path / "plain.yaml", tmp_path / "lab", "--out", tmp_path / "out", "-j", "1")
    assert skipped.returncode == 3
    with open(tmp_path / "out" / "results.csv") as handle:
        assert "cartilage_area [mm^2]" in handle.readline()


def test_read_ply_fields_keeps_scalar_columns_apart_from_a_field_of_the_stem_name(tmp_path):
    import numpy as np

    from cartpipe.meshio import read_ply_fields, write_mesh
    from cartpipe.values import Mesh

    mesh = Mesh.from_arrays(np.eye(3), np.array([[0, 1, 2]]), label="m").with_fields(
        vertex={"t_0": np.ones(3), "t_1": np.zeros(3), "t": np.arange(3.0), "p": np.eye(3)},
        face={"piece": np.array([4])}, step="test")
    write_mesh(mesh, tmp_path / "m.ply")
    _, _, vertex_fields, face_fields = read_ply_fields(tmp_path / "m.ply")
    assert sorted(vertex_fields) == ["p", "t", "t_0", "t_1"] and vertex_fields["p"].shape == (3, 3)
    assert list(face_fields) == ["piece"] and face_fields["piece"].tolist() == [4]
    assert Mesh.from_arrays(np.zeros((0, 3)), np.zeros((0, 3), dtype=int), label="e").vertex_normals.shape == (0, 3)
