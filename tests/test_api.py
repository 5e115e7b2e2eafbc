"""The Python API (cartpipe.run, cartpipe.batch) as a notebook user calls it, and the manual's example (docs/python-api.md)."""

from __future__ import annotations

import doctest
import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
import trimesh

import cartpipe
from cartpipe.errors import MeshFileError, UserError
from tests.conftest import REPO, SYNTHETIC

CLEAN = SYNTHETIC / "layer-clean"
VOLATILE = {"created", "seconds_total", "seconds", "peak_memory_mb"}


def stable(value):
    """A result document without its timings, memory figures and creation time (at any depth)."""
    if isinstance(value, dict):
        return {k: stable(v) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [stable(v) for v in value]
    return value


@pytest.fixture(scope="module")
def volume_run():
    return cartpipe.run("volume", cartilage=CLEAN / "cartilage.ply", bone=CLEAN / "bone.ply", d0_mm=2.5)


def test_run_volume_by_name(volume_run):
    truth = json.loads((CLEAN / "truth.json").read_text())["truth"]
    assert isinstance(volume_run.results["volume"], float)
    assert volume_run.units["volume"] == "mm^3"
    assert volume_run.results["volume"] == pytest.approx(truth["cartilage_volume"]["value"], rel=1e-3)
    assert volume_run.document["params"]["d0_mm"] == 2.5


def test_meshes_are_trimesh_with_fields(volume_run):
    closed = volume_run.meshes["closed"]
    assert isinstance(closed, trimesh.Trimesh) and closed.is_watertight
    # trimesh computes the enclosed volume on its own (divergence theorem over its faces)
    assert closed.volume == pytest.approx(volume_run.results["volume"], rel=1e-9)
    cartilage = volume_run.meshes["cartilage"]
    assert cartilage.vertex_attributes["distance"].shape == (len(cartilage.vertices),)
    assert cartilage.vertex_attributes["closest_point"].shape == (len(cartilage.vertices), 3)
    assert cartilage.metadata["label"] == "cartilage"
    # the fields are copies: changing them cannot reach into the run
    cartilage.vertex_attributes["distance"][:] = -1
    assert np.all(cartilage.vertex_attributes["distance"] == -1)


def test_document_is_what_the_cli_prints(volume_run, cli):
    printed = cli("run", "volume", f"cartilage={CLEAN / 'cartilage.ply'}", f"bone={CLEAN / 'bone.ply'}",
                  "--set", "d0_mm=2.5", "--json", check_json=True)
    assert stable(printed) == stable(volume_run.document)
    assert json.loads(json.dumps(volume_run.document)) == volume_run.document


def test_specimen_folder_and_file_override():
    by_folder = cartpipe.run("area", SYNTHETIC / "layer-scan", surface=CLEAN / "bone.ply")
    direct = cartpipe.run("area", surface=CLEAN / "bone.ply")
    assert by_folder.results == direct.results
    assert by_folder.document["inputs"]["surface"]["path"] == str(CLEAN / "bone.ply")


def test_to_frame(volume_run):
    import pandas  # a test extra (cartpipe[pandas]): installed wherever the tests run

    frame = volume_run.to_frame()
    assert isinstance(frame, pandas.DataFrame)
    assert list(frame.index) == list(volume_run.results)
    assert frame.loc["volume", "value"] == volume_run.results["volume"]
    assert frame.loc["volume", "unit"] == "mm^3"


def test_to_frame_without_pandas(volume_run, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now raises ImportError
    with pytest.raises(ImportError, match=r"needs pandas.*pip install pandas"):
        volume_run.to_frame()


@pytest.mark.parametrize("values, cli_args, cls", [
    ({"cartilage": CLEAN / "cartilage.ply", "bone": CLEAN / "missing_bone.ply"},
     [f"cartilage={CLEAN / 'cartilage.ply'}", f"bone={CLEAN / 'missing_bone.ply'}"], UserError),
    ({"cartilage": CLEAN / "cartilage.ply", "bone": CLEAN / "bone.ply", "d0_mm": -1},
     [f"cartilage={CLEAN / 'cartilage.ply'}", f"bone={CLEAN / 'bone.ply'}", "--set", "d0_mm=-1"], UserError),
    ({"cartilage": CLEAN / "truth.json", "bone": CLEAN / "bone.ply"},
     [f"cartilage={CLEAN / 'truth.json'}", f"bone={CLEAN / 'bone.ply'}"], MeshFileError),
])
def test_errors_carry_the_cli_message(cli, values, cli_args, cls):
    with pytest.raises(cls) as caught:
        cartpipe.run("volume", **values)
    completed = cli("run", "volume", *cli_args)
    assert completed.returncode == 2
    assert completed.stderr.strip().splitlines()[-1] == f"cartpipe: error: {caught.value}"


def test_unknown_name_and_missing_input():
    with pytest.raises(UserError, match=r"has no input or param 'd0'.*params: units, d0_mm"):
        cartpipe.run("volume", SYNTHETIC / "layer-scan", d0=2.0)
    with pytest.raises(UserError, match=r"missing input bone.*bone=PATH"):
        cartpipe.run("volume", cartilage=CLEAN / "cartilage.ply")
    with pytest.raises(UserError, match=r"no built-in pipeline 'volum'; did you mean 'volume'"):
        cartpipe.run("volum", SYNTHETIC / "layer-scan")


def test_numpy_values_are_taken_as_the_numbers_they_hold():
    # A notebook loop over np.linspace gives numpy scalars: they were refused as "a YAML int64".
    plain = cartpipe.run("volume", CLEAN, d0_mm=2.5, denoise_iterations=3)
    with_numpy = cartpipe.run("volume", CLEAN, d0_mm=np.float32(2.5), denoise_iterations=np.int64(3))
    assert with_numpy.results == plain.results
    assert with_numpy.document["params"]["denoise_iterations"] == 3


def test_a_mesh_object_or_a_batch_wide_input_is_refused_clearly(tmp_path):
    with pytest.raises(UserError, match=r"input cartilage: give a file path, not a Trimesh"):
        cartpipe.run("solid-volume", cartilage=trimesh.creation.icosphere())
    (tmp_path / "a").mkdir()
    # A batch binds the inputs per specimen: a cartilage given once was silently ignored.
    with pytest.raises(UserError, match=r"cartilage is an input .* a batch binds it in every specimen folder"):
        cartpipe.batch("solid-volume", tmp_path, cartilage=CLEAN / "cartilage.ply")


def test_batch(tmp_path):
    specimens = tmp_path / "specimens"
    for name in ("a", "b"):
        shutil.copytree(CLEAN, specimens / name)
    (specimens / "empty").mkdir()
    result = cartpipe.batch("solid-volume", specimens, out=tmp_path / "out", jobs=1)
    # layer-clean's cartilage is an open scan: the volume kernel refuses it, for each specimen
    assert result.status == {"a": "failed", "b": "failed", "empty": "skipped"}
    assert "is not a closed" in result.errors["a"] and "matches no file" in result.errors["empty"]
    assert not result.ok

    batch = cartpipe.batch("volume", specimens, out=tmp_path / "volume", jobs=1, d0_mm=2.5)
    single = cartpipe.run("volume", CLEAN, d0_mm=2.5)
    assert set(batch.results) == {"a", "b"}
    for name in ("a", "b"):
        assert batch.results[name] == single.results
        assert batch.documents[name]["params"]["d0_mm"] == 2.5
        assert isinstance(batch.meshes[name]["closed.ply"], trimesh.Trimesh)
    assert batch.units == single.units
    assert batch.summary["results"]["volume"]["n"] == 2
    frame = batch.to_frame()
    assert list(frame.index) == ["a", "b", "empty"]
    assert frame.loc["a", "volume"] == single.results["volume"]
    assert frame.loc["empty", "status"] == "skipped"


def test_batch_without_out_removes_its_folder(tmp_path):
    (tmp_path / "specimens" / "a").mkdir(parents=True)
    shutil.copy(CLEAN / "bone.ply", tmp_path / "specimens" / "a")
    result = cartpipe.batch("area", tmp_path / "specimens", jobs=1)
    folder = result.out
    assert result.results["a"]["area"] > 0 and folder.is_dir()
    del result
    import gc

    gc.collect()
    assert not folder.exists()


def test_import_cartpipe_is_cheap():
    code = ("import sys, cartpipe; heavy = [m for m in ('numpy', 'trimesh', 'scipy', 'cartpipe.registry') "
            "if m in sys.modules]; print(heavy); cartpipe.kernel; cartpipe.run; print(callable(cartpipe.batch))")
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True)
    assert completed.stdout.split("\n")[:2] == ["[]", "True"]


def manual_python_example() -> str:
    text = (REPO / "docs" / "python-api.md").read_text()
    return re.search(r"```python\n(.*?)```", text, re.S).group(1)


def test_manual_example(tmp_path, monkeypatch):
    """The Python API page's example (docs/python-api.md), run as a doctest in an empty folder."""
    monkeypatch.chdir(tmp_path)
    test = doctest.DocTestParser().get_doctest(manual_python_example(), {}, "docs/python-api.md",
                                                "docs/python-api.md", 0)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    output = []
    runner.run(test, out=output.append)
    assert runner.failures == 0, "".join(output)
    assert runner.tries >= 10


def test_run_on_a_real_hip(real_data):
    """The API's volume of a real closed cartilage solid, against manifold3d's own volume of the file."""
    from tests.test_cli import manifold_volume_area

    path = real_data / "hip-libhip-m3" / "m3_cg_jnt_rhip_fc_wo_gap.stl"
    result = cartpipe.run("solid-volume", cartilage=path)
    volume, area = manifold_volume_area(path)
    assert result.results["volume"] == pytest.approx(volume, rel=1e-9)
    assert result.results["area"] == pytest.approx(area, rel=1e-9)
    assert result.meshes["cartilage"].is_watertight


def test_units_param_on_the_real_knee_in_metres(real_data):
    knee = real_data / "knee-lenhart2015"
    values = {"cartilage": knee / "lenhart2015-R-tibia-cartilage.stl",
              "bone": knee / "lenhart2015-R-tibia-subchondral-bone.stl"}
    with pytest.raises(UserError, match="units"):  # metres read as mm: load refuses, naming the units param
        cartpipe.run("thickness-multipart", **values)
    result = cartpipe.run("thickness-multipart", **values, units="m")
    assert result.document["params"]["units"] == "m"
    assert 0.5 < result.results["thickness_mean"] < 3.0  # mm: articular cartilage of the tibial plateau
    assert result.units["thickness_mean"] == "mm"
