"""The bad-input corpus (issue 9): every case through volume, thickness and contact.

Each case has one asserted outcome per pipeline: exit 0 with results within a
stated tolerance of the clean specimen's, or exit 2 with a specific message. No
case may print a traceback or leave an output folder (or its staging folder).
Cases that ask for ``repair`` are also run with a ``repair`` step after each load.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import resource

import pytest

from cartpipe.apps.cli import main
from tests.conftest import REPO, run_cli
from tests.corpus.build import PAIR_CASES, SINGLE_FILE_CASES, build_case, clean_pairs, write_large_mesh

PIPELINES = {"volume": "layer", "thickness": "layer", "contact": "contact"}
MAIN_RESULT = {"volume": "volume", "thickness": "thickness_mean", "contact": "contact_area"}

READ_ERRORS = {
    "empty": "file is empty",
    "zero_faces": "no faces (a point cloud?)",
    "text_named_ply": "not a readable PLY mesh",
    "truncated_binary": "not a readable PLY mesh: the data does not match the element counts in its header",
    "nan": "1 vertices have NaN or Inf coordinates",
    "inf": "1 vertices have NaN or Inf coordinates",
    "index_out_of_range": "face indices out of range",
    "metres": "looks like it is in metres",
    "one_triangle": "the mesh has only 1 triangle",
    "duplicate_vertices": "touch through",
}
HOLE_FILL_NEEDS_REPAIR = "cannot be hole-filled"
WINDING_NEEDS_REPAIR = "edges with inconsistent winding"
# (pipeline, case) -> message of the exit-2 error; cases not listed succeed (OK_TOLERANCE).
ERRORS = {(pipeline, case): words for case, words in READ_ERRORS.items() for pipeline in PIPELINES}
ERRORS.update({
    ("volume", "degenerate_and_duplicate_faces"): "81 non-manifold edges and 7 edges with inconsistent winding",
    ("thickness", "degenerate_and_duplicate_faces"): "81 non-manifold edges and 7 edges with inconsistent winding",
    ("contact", "degenerate_and_duplicate_faces"): WINDING_NEEDS_REPAIR,
    ("volume", "nonmanifold_edges"): "1 non-manifold edges",
    ("thickness", "nonmanifold_edges"): "1 non-manifold edges",
    ("volume", "flipped_patch"): WINDING_NEEDS_REPAIR,
    ("thickness", "flipped_patch"): WINDING_NEEDS_REPAIR,
    ("contact", "flipped_patch"): WINDING_NEEDS_REPAIR,
    ("volume", "no_overlap"): "the two surfaces do not overlap",
    ("thickness", "no_overlap"): "the two surfaces do not overlap",
    ("contact", "no_overlap"): "'surface_a' and 'surface_b' do not overlap",
    ("thickness", "swapped"): "check that the cartilage and bone input files are not swapped",
})
# The hint every error above must end with, where the fix is a pipeline step.
REPAIR_HINTS = {"duplicate_vertices": "add a `repair` step before",
                "degenerate_and_duplicate_faces": "`repair`", "nonmanifold_edges": "`repair`",
                "flipped_patch": "`repair`"}
# (pipeline, case) -> (relative tolerance of the main result against the clean specimen, warning words or None).
OK_TOLERANCE = {
    # largest_component is edge-connected: the tent touching at one vertex is dropped as a fragment.
    ("volume", "nonmanifold_vertex"): (1e-6, None),
    ("thickness", "nonmanifold_vertex"): (1e-6, None),
    ("contact", "nonmanifold_vertex"): (1e-6, None),
    ("contact", "nonmanifold_edges"): (0.005, "1 non-manifold edges"),
    ("volume", "swapped"): (1e-5, "the two files are swapped"),
    ("contact", "swapped"): (0.05, None),  # the contact area measured on B instead of A
}
CASES = SINGLE_FILE_CASES + PAIR_CASES
REPAIRED = ("degenerate_and_duplicate_faces", "duplicate_vertices", "nonmanifold_edges", "nonmanifold_vertex",
            "flipped_patch")
# Relative tolerance of the main result after repair: duplicate faces leave the surface as it was; the
# fin goes with the two surface faces on its edge, whose hole fill_holes closes on the fitted surface;
# the flipped patch is re-wound in place; the tent at the non-manifold vertex is split off and dropped.
REPAIR_TOLERANCE = 1e-6


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    """Case folders per pair kind, and each pipeline's results on the clean specimen."""
    root = tmp_path_factory.mktemp("corpus")
    pairs = clean_pairs(root)
    folders = {kind: {case: build_case(case, pair, root / kind / case) for case in CASES}
               for kind, pair in pairs.items()}
    clean = {pipeline: run_pipeline(REPO / "pipelines" / f"{pipeline}.yaml", pairs[kind][0].parent)["results"]
             for pipeline, kind in PIPELINES.items()}
    return {"folders": folders, "clean": clean}


def run_pipeline(pipeline_path, folder, *extra, out=None):
    """Run in-process; return the result document, or raise AssertionError with stderr on failure."""
    rc, stdout, stderr = run_in_process(pipeline_path, folder, *extra, out=out)
    assert rc == 0, stderr
    return json.loads(stdout)


def run_in_process(pipeline_path, folder, *extra, out=None):
    stdout, stderr = io.StringIO(), io.StringIO()
    args = ["run", str(pipeline_path), str(folder), "--json", *extra] + (["--out", str(out)] if out else [])
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        rc = main(args)
    assert "Traceback" not in stderr.getvalue()
    return rc, stdout.getvalue(), stderr.getvalue()


def assert_nothing_written(out):
    assert not out.exists()
    assert not list(out.parent.glob(f".{out.name}.cartpipe-*"))


def relative_error(document, clean, pipeline):
    name = MAIN_RESULT[pipeline]
    return abs(document["results"][name]["value"] / clean[pipeline][name]["value"] - 1)


def with_repair(pipeline, tmp_path):
    """A copy of a shipped pipeline with a ``repair`` step after every ``load``."""
    lines = (REPO / "pipelines" / f"{pipeline}.yaml").read_text().splitlines()
    patched = []
    for line in lines:
        patched.append(line)
        if line.startswith("  - load:"):
            patched.append("  - repair")
    path = tmp_path / f"{pipeline}-repaired.yaml"
    path.write_text("\n".join(patched) + "\n")
    return path


def test_every_case_has_an_outcome_for_every_pipeline():
    for pipeline in PIPELINES:
        for case in CASES:
            assert ((pipeline, case) in ERRORS) != ((pipeline, case) in OK_TOLERANCE), (pipeline, case)


@pytest.mark.parametrize("pipeline", PIPELINES)
@pytest.mark.parametrize("case", CASES)
def test_case_outcome(corpus, tmp_path, pipeline, case):
    out = tmp_path / "out"
    folder = corpus["folders"][PIPELINES[pipeline]][case]
    rc, stdout, stderr = run_in_process(REPO / "pipelines" / f"{pipeline}.yaml", folder, out=out)
    if (pipeline, case) in ERRORS:
        assert rc == 2, stderr
        assert stderr.startswith("cartpipe: error: ") and ERRORS[pipeline, case] in stderr, stderr
        if case in REPAIR_HINTS:
            assert REPAIR_HINTS[case] in stderr, stderr
        assert stdout == ""
        assert_nothing_written(out)
        return
    assert rc == 0, stderr
    document = json.loads(stdout)
    tolerance, warning = OK_TOLERANCE[pipeline, case]
    assert relative_error(document, corpus["clean"], pipeline) <= tolerance
    if warning is None:
        assert document["warnings"] == []
    else:
        assert any(warning in w for w in document["warnings"]), document["warnings"]
    assert (out / "results.json").is_file()


@pytest.mark.parametrize("pipeline", PIPELINES)
@pytest.mark.parametrize("case", REPAIRED)
def test_repair_step_gives_the_clean_result(corpus, tmp_path, pipeline, case):
    folder = corpus["folders"][PIPELINES[pipeline]][case]
    document = run_pipeline(with_repair(pipeline, tmp_path), folder)
    assert relative_error(document, corpus["clean"], pipeline) <= REPAIR_TOLERANCE
    assert not any("genus" in w or "non-manifold" in w for w in document["warnings"]), document["warnings"]


@pytest.mark.parametrize("pipeline", PIPELINES)
def test_metres_with_units_m_gives_the_clean_result(corpus, pipeline):
    document = run_pipeline(REPO / "pipelines" / f"{pipeline}.yaml", corpus["folders"][PIPELINES[pipeline]]["metres"],
                            "--set", "units=m")
    for name, clean in corpus["clean"][pipeline].items():
        assert document["results"][name]["value"] == pytest.approx(clean["value"], rel=1e-6, abs=1e-5), name


def test_swapped_volume_reports_the_areas_exchanged(corpus):
    document = run_pipeline(REPO / "pipelines" / "volume.yaml", corpus["folders"]["layer"]["swapped"])
    clean = corpus["clean"]["volume"]
    assert document["results"]["cartilage_area"]["value"] == pytest.approx(clean["bone_area"]["value"], rel=1e-6)
    assert document["results"]["bone_area"]["value"] == pytest.approx(clean["cartilage_area"]["value"], rel=1e-6)
    assert document["results"]["mean_thickness"]["value"] == pytest.approx(clean["mean_thickness"]["value"],
                                                                             rel=1e-5)


@pytest.mark.parametrize("pipeline, case", [("volume", "metres"), ("contact", "duplicate_vertices"),
                                            ("thickness", "truncated_binary")])
def test_as_a_user_sees_it(corpus, tmp_path, pipeline, case):
    out = tmp_path / "out"
    completed = run_cli("run", REPO / "pipelines" / f"{pipeline}.yaml", corpus["folders"][PIPELINES[pipeline]][case],
                        "--out", out)
    assert completed.returncode == 2
    assert "Traceback" not in completed.stderr
    assert ERRORS[pipeline, case] in completed.stderr.splitlines()[-1]
    assert_nothing_written(out)


def test_two_million_faces_load_inspect_and_measure_within_memory(tmp_path):
    path = write_large_mesh(tmp_path / "cartilage_large.ply")
    inspected = run_cli("inspect", "--json", path)
    assert inspected.returncode == 0, inspected.stderr
    report = json.loads(inspected.stdout)
    assert report["faces"] >= 2_000_000 and report["closed"] and report["nonmanifold_edges"] == 0
    document = run_cli("run", REPO / "pipelines" / "solid-volume.yaml", path, "--json", check_json=True)
    peak_children_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    # solid-volume within 1.5 GB; the largest child (inspect's full diagnosis included) within 2 GB
    assert document["peak_memory_mb"] < 1500, document["peak_memory_mb"]
    assert peak_children_mb < 2048, peak_children_mb
    # the inscribed polyhedron of a 20 mm sphere with ~0.05 mm edges
    assert document["results"]["volume"]["value"] == pytest.approx(4 / 3 * math.pi * 20.0 ** 3, rel=1e-4)
