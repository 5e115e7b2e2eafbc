import json

import numpy as np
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


def test_an_unmerged_export_is_named_so_and_stray_vertices_do_not_hide_the_surfaces_extent():
    # "11984 separate components, 11984 of them substantial (e.g. two tibial plateaus)", and "extent 173.5"
    # for a 52 mm surface with 20 stray vertices far away.
    import trimesh

    from cartpipe.apps.inspect import format_report
    from cartpipe.geometry.diagnose import diagnose
    from cartpipe.kernels._support import MIN_PART_FRACTION

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=25.0)
    soup = sphere.vertices[sphere.faces].reshape(-1, 3)
    report = diagnose(soup, np.arange(len(soup)).reshape(-1, 3), MIN_PART_FRACTION)
    assert any("unmerged export" in p for p in report["problems"])
    assert not any("substantial" in p for p in report["problems"])
    stray = np.vstack([sphere.vertices, [[500.0, 0, 0]]])
    text = format_report("s.ply", diagnose(stray, sphere.faces, MIN_PART_FRACTION))
    assert "without stray vertices and specks spans 50" in text
