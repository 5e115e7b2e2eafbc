import json

import trimesh

from tests.conftest import icosphere_mesh


def test_inspect_reports_units_components_and_holes(cli, tmp_path):
    sphere = icosphere_mesh(radius=0.02, subdivisions=2)
    path = tmp_path / "knee_in_metres.stl"
    mesh = trimesh.Trimesh(sphere.vertices, sphere.faces[5:])
    trimesh.util.concatenate([mesh, trimesh.Trimesh([[0.05, 0.05, 0.05], [0.051, 0.05, 0.05], [0.05, 0.051, 0.05]], [[0, 1, 2]])]).export(path)
    text = cli("inspect", path)
    assert text.returncode == 0
    assert "probably in metres" in text.stdout and "2 separate components" in text.stdout
    report = json.loads(cli("inspect", path, "--json").stdout)
    assert report["components"] == 2 and report["units_guess"] == "m" and report["boundary_loops"] == 2


def test_inspect_unreadable_file_exits_2(cli, tmp_path):
    path = tmp_path / "broken.ply"
    path.write_text("garbage")
    completed = cli("inspect", path)
    assert completed.returncode == 2 and "broken.ply" in completed.stderr


def test_inspect_does_not_advise_dropping_a_substantial_part(cli, tmp_path):
    # Two plateaus are two substantial parts: `largest_component` (the old advice) would drop one.
    cap = icosphere_mesh(radius=10.0, subdivisions=3)
    plateaus = trimesh.util.concatenate([trimesh.Trimesh(cap.vertices, cap.faces),
                                         trimesh.Trimesh(cap.vertices + [30.0, 0, 0], cap.faces)])
    path = tmp_path / "two_plateaus.ply"
    plateaus.export(path)
    report = json.loads(cli("inspect", path, "--json").stdout)
    assert report["components"] == 2 and report["substantial_components"] == 2
    problem = next(p for p in report["problems"] if "components" in p)
    assert "keep every substantial part" in problem and "measure the largest only" in problem
