"""Thickness maps of real joints against a reference computed here, as a careful user would check them.

The reference does not use cartpipe's ray code: area-weighted bone normals in numpy and
trimesh's own Embree ray query with all hits along each ray. For a closed cartilage
solid (the libhip hips) a bone vertex's thickness is the 2-hit segment from where its
ray enters the solid (or the vertex itself, when it is inside) to where it leaves; for an
open articular surface (the Lenhart knee) the first hit ahead. cartpipe runs through the
CLI with the shipped pipelines, as a user runs it. Skipped when ../shared/real-data is absent.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
try:  # Embree, where embreex has wheels
    from trimesh.ray.ray_pyembree import RayMeshIntersector
except ImportError:  # Linux aarch64: trimesh's own ray-triangle test (rtree, in the test extra there)
    from trimesh.ray.ray_triangle import RayMeshIntersector

from tests.conftest import REPO

HIPS = {
    "m3-left": ("hip-libhip-m3/m3_cg_jnt_lhip_fc_wo_gap.stl", "hip-libhip-m3/m3_lfemur_mm.stl"),
    "m3-right": ("hip-libhip-m3/m3_cg_jnt_rhip_fc_wo_gap.stl", "hip-libhip-m3/m3_rfemur_mm.stl"),
    "m4": ("hip-libhip-m4-m7/m4/m4_cg_jnt_rhip_fc_wo_gap.stl", "hip-libhip-m4-m7/m4/m4_rfemur_mm.stl"),
    "m7": ("hip-libhip-m4-m7/m7/m7_cg_jnt_rhip_fc_wo_gap.stl", "hip-libhip-m4-m7/m7/m7_rfemur_mm.stl"),
}
KNEE = {
    "patella": ("thickness.yaml", "lenhart2015-R-patella-cartilage.stl", "lenhart2015-R-patella-bone.stl"),
    "tibia": ("thickness-multipart.yaml", "lenhart2015-R-tibia-cartilage.stl", "lenhart2015-R-tibia-bone.stl"),
}
MAX_GAP_MM, MAX_MM = 0.5, 10.0
# Rays start this far behind the bone vertex so that a solid the bone slightly penetrates is entered.
BACK_MM = 1.0
# The lead's acceptance targets against a 2-hit reference along the bone normal.
MEDIAN_TARGET_MM, P99_TARGET_MM = 0.03, 0.3
DOCUMENTED_CATEGORIES = {"sample", "outside_footprint", "side_wall", "no_exit", "crosses_bone", "enters_twice",
                         "grazing", "no_normal"}


def largest_part(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(mesh.faces))
    if labels.max() == 0:
        return mesh
    return mesh.submesh([np.flatnonzero(labels == np.bincount(labels).argmax())], append=True)


def area_weighted_normals(mesh: trimesh.Trimesh) -> np.ndarray:
    v, f = mesh.vertices, mesh.faces
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    normals = np.zeros_like(v)
    for corner in range(3):
        np.add.at(normals, f[:, corner], cross)
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


def all_hits(target: trimesh.Trimesh, origins, directions):
    """Every crossing of every ray: ray index, signed distance from the origin, and whether it leaves the solid."""
    locations, ray, face = RayMeshIntersector(target).intersects_location(origins, directions, multiple_hits=True)
    distance = np.einsum("ij,ij->i", locations - origins[ray], directions[ray])
    leaving = np.einsum("ij,ij->i", target.face_normals[face], directions[ray]) > 0
    order = np.lexsort((distance, ray))
    return ray[order], distance[order], leaving[order]


def solid_reference(solid: trimesh.Trimesh, bone: trimesh.Trimesh) -> np.ndarray:
    """2-hit thickness of a closed solid at every bone vertex (NaN where the ray is not under the cartilage)."""
    normals = area_weighted_normals(bone)
    near = np.flatnonzero(cKDTree(solid.vertices).query(bone.vertices, distance_upper_bound=MAX_MM)[0] < np.inf)
    ray, distance, leaving = all_hits(solid, bone.vertices[near] - BACK_MM * normals[near], normals[near])
    distance = distance - BACK_MM  # from the bone vertex
    # The exit: the first crossing ahead of the vertex that leaves the solid (not the surface at the vertex).
    candidate = np.flatnonzero(leaving & (distance > 1e-6))
    first = candidate[np.unique(ray[candidate], return_index=True)[1]]
    entry = np.zeros(len(first))
    has_previous = (first > 0) & (ray[np.maximum(first - 1, 0)] == ray[first])
    previous = first - 1
    entering_before = has_previous & ~leaving[np.maximum(previous, 0)]
    entry[entering_before] = np.maximum(distance[previous[entering_before]], 0.0)
    # Under the footprint: inside the solid or entering it within the gap; the previous crossing, if any,
    # must be the entry (a leaving one means the vertex is outside, past an earlier piece of the solid).
    ok = (~has_previous | entering_before) & (entry <= MAX_GAP_MM)
    thickness = distance[first] - entry
    ok &= thickness <= MAX_MM
    values = np.full(len(bone.vertices), np.nan)
    values[near[ray[first[ok]]]] = thickness[ok]
    return values


def surface_reference(cartilage: trimesh.Trimesh, bone: trimesh.Trimesh) -> np.ndarray:
    """First hit ahead along the bone normal on an open articular surface (NaN without one)."""
    normals = area_weighted_normals(bone)
    ray, distance, _ = all_hits(cartilage, bone.vertices, normals)
    ahead = np.flatnonzero((distance > 0) & (distance <= MAX_MM))
    first = ahead[np.unique(ray[ahead], return_index=True)[1]]
    values = np.full(len(bone.vertices), np.nan)
    values[ray[first]] = distance[first]
    return values


def run_pipeline(cli, tmp_path, pipeline, cartilage, bone, *extra):
    out = tmp_path / "out"
    completed = cli("run", REPO / "pipelines" / pipeline, f"cartilage={cartilage}", f"bone={bone}",
                    "--out", out, "--json", "--quiet", *extra)
    assert completed.returncode == 0, completed.stderr
    document = json.loads(completed.stdout)
    saved = trimesh.load(out / "bone_thickness.ply", process=False)
    field = np.asarray(saved.metadata["_ply_raw"]["vertex"]["data"]["thickness"], dtype=np.float64)
    report = next(step["report"] for step in document["steps"] if step["kernel"] == "thickness")
    results = {name: entry["value"] for name, entry in document["results"].items()}
    return results, report, saved.vertices, field


def on_bone(bone_vertices, saved_vertices, field):
    """The saved field moved onto the bone's vertices (the saved mesh is the bone, or a part of it)."""
    distance, index = cKDTree(bone_vertices).query(saved_vertices)
    assert distance.max() < 1e-4  # the PLY stores float32 coordinates
    values = np.full(len(bone_vertices), np.nan)
    values[index] = field
    return values


def compare(measured, reference, results):
    both = np.isfinite(measured) & np.isfinite(reference)
    difference = np.abs(measured - reference)[both]
    median, p99 = np.median(difference), np.percentile(difference, 99)
    assert median <= MEDIAN_TARGET_MM and p99 <= P99_TARGET_MM, (median, p99)
    # Nearly every reference sample is measured, and cartpipe measures nowhere the reference has nothing.
    assert both.sum() >= 0.97 * np.isfinite(reference).sum()
    assert (np.isfinite(measured) & ~np.isfinite(reference)).sum() <= 0.01 * both.sum()
    # The reported extremes are real 2-hit segments inside the reference's range, not border artefacts.
    low, high = np.nanmin(reference), np.nanmax(reference)
    assert low - 0.02 <= results["thickness_min"] and results["thickness_max"] <= high + 0.02
    for extreme in (np.nanargmin(measured), np.nanargmax(measured)):
        assert np.isfinite(reference[extreme]) and abs(measured[extreme] - reference[extreme]) < 0.05
    assert results["thickness_min"] > 0 and results["thickness_cov"] is not None
    assert results["thickness_p95"] == pytest.approx(np.nanpercentile(reference, 95), rel=0.03)
    assert results["thickness_median"] == pytest.approx(np.nanmedian(reference), rel=0.03)
    return median, p99


@pytest.mark.parametrize("name", sorted(HIPS))
def test_hip_thickness_matches_a_two_hit_reference(real_data, cli, tmp_path, name):
    cartilage_file, bone_file = (real_data / path for path in HIPS[name])
    results, report, saved_vertices, field = run_pipeline(cli, tmp_path, "mri-thickness.yaml", cartilage_file,
                                                          bone_file)
    bone = largest_part(trimesh.load(bone_file))
    solid = largest_part(trimesh.load(cartilage_file))
    compare(on_bone(bone.vertices, saved_vertices, field), solid_reference(solid, bone), results)
    # Every ray is accounted for, in the documented categories; the misses are the rays that are no sample.
    categories = report["rays_by_category"]
    assert set(categories) <= DOCUMENTED_CATEGORIES
    assert report["rays"] == sum(n for c, n in categories.items() if c not in ("outside_footprint", "no_normal"))
    assert report["misses"] == report["rays"] - categories["sample"]
    assert results["thickness_miss_fraction"] == pytest.approx(100.0 * report["misses"] / report["rays"])
    assert report["normal_tilt_deg"]["median"] < 2.0


@pytest.mark.parametrize("name", sorted(KNEE))
def test_knee_thickness_matches_a_first_hit_reference(real_data, cli, tmp_path, name):
    pipeline, cartilage_name, bone_name = KNEE[name]
    folder = real_data / "knee-lenhart2015"
    results, report, saved_vertices, field = run_pipeline(cli, tmp_path, pipeline, folder / cartilage_name,
                                                          folder / bone_name, "--set", "units=m")
    bone = trimesh.load(folder / bone_name)
    bone.apply_scale(1000.0)
    cartilage = trimesh.load(folder / cartilage_name)
    cartilage.apply_scale(1000.0)
    compare(on_bone(bone.vertices, saved_vertices, field), surface_reference(cartilage, bone), results)
    assert report["outside_footprint"] > 0.5 * len(bone.vertices)  # a closed bone, cartilage on one side
    assert report["misses"] == report["hits_behind"] + report["occluded"] + report["starts_on_cartilage"]


def assert_same_results(measured, expected):
    """The same results, to rounding: a file written back (STL) joins its vertices in another order."""
    assert measured.keys() == expected.keys()
    for name, value in expected.items():
        assert measured[name] == pytest.approx(value, rel=1e-5, abs=1e-6), name


def inside_out(mesh_file, folder):
    """``mesh_file`` written with every face reversed (normals into the bone), as a wrong export would be."""
    mesh = trimesh.load(mesh_file, process=False)
    path = folder / f"inside_out_{mesh_file.name}"
    trimesh.Trimesh(mesh.vertices, mesh.faces[:, ::-1], process=False).export(path)
    return path


@pytest.mark.parametrize("case", ["m4", "patella"])
def test_a_closed_bone_wound_inwards_is_turned_outwards_with_the_same_map(real_data, cli, tmp_path, case):
    """Before: the m4 hip stopped blaming interpenetration, the patella suggested a `normals` param no
    pipeline set (exit 2 both); a closed bone knows its outside, so both now give the upright map."""
    if case == "m4":
        pipeline, (cartilage, bone), extra = "mri-thickness.yaml", (real_data / p for p in HIPS["m4"]), ()
    else:
        folder = real_data / "knee-lenhart2015"
        pipeline, cartilage, bone = KNEE["patella"][0], folder / KNEE["patella"][1], folder / KNEE["patella"][2]
        extra = ("--set", "units=m")
    upright = run_pipeline(cli, tmp_path / "upright", pipeline, cartilage, bone, *extra)
    turned = run_pipeline(cli, tmp_path / "turned", pipeline, cartilage, inside_out(bone, tmp_path), *extra)
    assert_same_results(turned[0], upright[0])
    # the same map (the STL written back joins the vertices in another order: last digits only)
    np.testing.assert_allclose(np.sort(turned[3][np.isfinite(turned[3])]), np.sort(upright[3][np.isfinite(upright[3])]),
                               atol=1e-5)
    completed = cli("run", REPO / "pipelines" / pipeline, f"cartilage={cartilage}",
                    f"bone={inside_out(bone, tmp_path)}", "--out", tmp_path / "again", "--quiet", *extra)
    assert "is a closed surface and it is wound inwards" in completed.stderr and "faces were reversed" in completed.stderr


def test_an_open_bone_inside_out_is_measured_with_the_normals_param_the_message_names(real_data, cli, tmp_path):
    folder = real_data / "knee-lenhart2015"
    cartilage, bone = folder / "combined_tibia_femur_cartilage.stl", folder / "lenhart2015-R-femur-subchondral-bone.stl"
    stopped = cli("run", REPO / "pipelines" / "thickness.yaml", f"cartilage={cartilage}",
                  f"bone={inside_out(bone, tmp_path)}", "--set", "units=m", "--out", tmp_path / "stopped", "--quiet")
    assert stopped.returncode == 2 and "--set normals=flip or normals=auto" in stopped.stderr
    upright = run_pipeline(cli, tmp_path / "upright", "thickness.yaml", cartilage, bone, "--set", "units=m")
    for policy in ("flip", "auto"):
        measured = run_pipeline(cli, tmp_path / policy, "thickness.yaml", cartilage, inside_out(bone, tmp_path),
                                "--set", "units=m", "--set", f"normals={policy}")
        # the thickness map's figures (the trimming before it reads the reversed faces with other roundings)
        assert_same_results({k: v for k, v in measured[0].items() if k.startswith("thickness")},
                            {k: v for k, v in upright[0].items() if k.startswith("thickness")})


def test_a_solid_thicker_than_max_mm_is_warned_about_and_refused_as_between_open_surfaces(real_data, cli, tmp_path):
    """m3 left at max_mm 1.5: mean 1.043 mm against 1.298, 31 % misses, with no warning and exit 0; at 0.8: 0.480;
    at 0.3, 0.143 (rays from inside the solid that did not leave it within max_mm read as off the footprint)."""
    cartilage, bone = (real_data / path for path in HIPS["m3-left"])
    files = (f"cartilage={cartilage}", f"bone={bone}")
    warned = cli("run", REPO / "pipelines" / "mri-thickness.yaml", *files, "--set", "max_mm=1.5",
                 "--out", tmp_path / "warned", "--quiet")
    assert warned.returncode == 0 and "leave the cartilage solid only beyond max_mm = 1.5 mm" in warned.stderr
    for max_mm in ("0.8", "0.3", "0.1"):  # the footprint must not shrink with max_mm (0.3 read 0.143 mm, exit 0)
        refused = cli("run", REPO / "pipelines" / "mri-thickness.yaml", *files, "--set", f"max_mm={max_mm}",
                      "--out", tmp_path / f"refused{max_mm}", "--quiet")
        assert refused.returncode == 2 and "of the 8605 rays under the cartilage" in refused.stderr, max_mm
    plain = cli("run", REPO / "pipelines" / "mri-thickness.yaml", *files, "--out", tmp_path / "plain", "--quiet")
    assert plain.returncode == 0 and "max_mm" not in plain.stderr


def test_two_patellae_in_one_pair_of_files_are_each_measured_against_their_own_cartilage(real_data, cli, tmp_path):
    # Two copies 25.7 mm apart: rays from one bone's side read the other copy's cartilage (mean 2.602 mm,
    # max 9.997, 7528 rays, exit 0), and 100 mm apart 60 of them counted as cartilage thicker than max_mm.
    folder = real_data / "knee-lenhart2015"
    alone, *_ = run_pipeline(cli, tmp_path / "alone", "thickness.yaml", folder / "lenhart2015-R-patella-cartilage.stl",
                             folder / "lenhart2015-R-patella-bone.stl", "--set", "units=m")
    for shift in (0.0257, 0.1):
        files = []
        for name in ("lenhart2015-R-patella-cartilage.stl", "lenhart2015-R-patella-bone.stl"):
            mesh = trimesh.load(folder / name, process=False)
            both = trimesh.util.concatenate([mesh, mesh.copy().apply_translation([shift, 0.0, 0.0])])
            files.append(tmp_path / f"two_{shift}_{name}")
            both.export(files[-1])
        two, *_ = run_pipeline(cli, tmp_path / f"two{shift}", "thickness.yaml", *files, "--set", "units=m")
        assert two["thickness_rays"] == 2 * alone["thickness_rays"]
        for name in ("thickness_mean", "thickness_max", "thickness_median", "thickness_miss_fraction"):
            assert two[name] == pytest.approx(alone[name], rel=1e-4), name


def test_a_bone_sunk_into_the_cartilage_solid_is_warned_about(real_data, cli, tmp_path):
    # Every cartilage vertex moved 0.2 mm towards the femoral head's centre: the map's mean fell from 0.962
    # to 0.792 mm with no word (the bone 0.22 mm inside the solid over the whole footprint).
    folder = real_data / "hip-libhip-m3"
    solid = trimesh.load(folder / "m3_cg_jnt_rhip_fc_wo_gap.stl", process=False)
    points = np.asarray(solid.vertices)
    # The head's centre: a least-squares sphere through the cartilage's vertices.
    system = np.column_stack([2 * points, np.ones(len(points))])
    centre = np.linalg.lstsq(system, (points ** 2).sum(axis=1), rcond=None)[0][:3]
    inward = (centre - points) / np.linalg.norm(centre - points, axis=1, keepdims=True)
    sunk = tmp_path / "sunk.stl"
    trimesh.Trimesh(points + 0.2 * inward, solid.faces, process=False).export(sunk)
    out = tmp_path / "out"
    completed = cli("run", REPO / "pipelines" / "mri-thickness.yaml", f"cartilage={sunk}",
                    f"bone={folder / 'm3_rfemur_mm.stl'}", "--out", out, "--json", "--quiet")
    assert completed.returncode == 0, completed.stderr
    warnings = json.loads(completed.stdout)["warnings"]
    assert any("lies inside the cartilage solid" in w and "mm deep" in w for w in warnings), warnings
    # Shifted 1 mm off the head along the cartilage's middle direction instead: the far side lifts off
    # the femur, and 42 % of the rays were lost with no word on it.
    lifted = tmp_path / "lifted.stl"
    middle = points.mean(axis=0) - centre
    trimesh.Trimesh(points + middle / np.linalg.norm(middle), solid.faces, process=False).export(lifted)
    completed = cli("run", REPO / "pipelines" / "mri-thickness.yaml", f"cartilage={lifted}",
                    f"bone={folder / 'm3_rfemur_mm.stl'}", "--out", tmp_path / "lifted-out", "--json", "--quiet")
    assert completed.returncode == 0, completed.stderr
    document = json.loads(completed.stdout)
    report = next(step["report"] for step in document["steps"] if step["kernel"] == "thickness")
    assert report["footprint_share_of_bone_side"] < 0.6
    assert any("of the bone side of the cartilage solid" in w for w in document["warnings"]), document["warnings"]
    # Only the 30 % of it farthest along that direction lifted 0.8 mm: 30 % of the rays lost, mean -6.6 %.
    along = (points - centre) @ (middle / np.linalg.norm(middle))
    top = along > np.quantile(along, 0.7)
    partly = points + 0.8 * top[:, None] * (points - centre) / np.linalg.norm(points - centre, axis=1, keepdims=True)
    trimesh.Trimesh(partly, solid.faces, process=False).export(tmp_path / "partly.stl")
    completed = cli("run", REPO / "pipelines" / "mri-thickness.yaml", f"cartilage={tmp_path / 'partly.stl'}",
                    f"bone={folder / 'm3_rfemur_mm.stl'}", "--out", tmp_path / "partly-out", "--json", "--quiet")
    document = json.loads(completed.stdout)
    report = next(step["report"] for step in document["steps"] if step["kernel"] == "thickness")
    assert report["footprint_share_of_bone_side"] < 0.75
    assert any("of the bone side of the cartilage solid" in w for w in document["warnings"]), document["warnings"]
    plain = cli("run", REPO / "pipelines" / "mri-thickness.yaml", f"cartilage={folder / 'm3_cg_jnt_rhip_fc_wo_gap.stl'}",
                f"bone={folder / 'm3_rfemur_mm.stl'}", "--out", tmp_path / "plain", "--json", "--quiet")
    assert not json.loads(plain.stdout)["warnings"]


def test_a_bone_cropped_under_the_cartilage_is_warned_about(real_data, cli, tmp_path):
    # The m3 femur cut by a plane through its cartilage (at half the cartilage's half length along
    # its longest axis): the footprint shrank from 8572 to 6200 rays and the mean rose 2.7 %, no word.
    folder = real_data / "hip-libhip-m3"
    solid = trimesh.load(folder / "m3_cg_jnt_rhip_fc_wo_gap.stl")
    femur = trimesh.load(folder / "m3_rfemur_mm.stl")
    centre = solid.vertices.mean(axis=0)
    axis = np.linalg.svd(solid.vertices - centre, full_matrices=False)[2][0]
    cut = 0.5 * ((solid.vertices - centre) @ axis).max()
    cropped = femur.submesh([np.flatnonzero((femur.triangles_center - centre) @ axis < cut)], append=True)
    cropped.export(tmp_path / "cropped.stl")
    results, report, _, _ = run_pipeline(cli, tmp_path, "mri-thickness.yaml", folder / "m3_cg_jnt_rhip_fc_wo_gap.stl",
                                         tmp_path / "cropped.stl")
    document = json.loads((tmp_path / "out" / "results.json").read_text())
    assert results["thickness_rays"] < 0.8 * 8572
    assert report["solid_area_past_bone_end_mm2"] > 0.1 * solid.area
    assert any("past the end of the bone" in w for w in document["warnings"]), document["warnings"]
    whole, whole_report, _, _ = run_pipeline(cli, tmp_path / "whole", "mri-thickness.yaml",
                                             folder / "m3_cg_jnt_rhip_fc_wo_gap.stl", folder / "m3_rfemur_mm.stl")
    assert whole_report["solid_area_past_bone_end_mm2"] == 0.0 and whole["thickness_rays"] == 8572
    # Cut only 2 mm inside the cartilage's far rim: 183 of 8572 rays lost, a narrow band past the end,
    # still named (a reach of twice the median thickness had hidden it).
    rim = femur.submesh([np.flatnonzero((femur.triangles_center - centre) @ axis
                                        < ((solid.vertices - centre) @ axis).max() - 2.0)], append=True)
    rim.export(tmp_path / "rim.stl")
    _, rim_report, _, _ = run_pipeline(cli, tmp_path / "rim", "mri-thickness.yaml",
                                       folder / "m3_cg_jnt_rhip_fc_wo_gap.stl", tmp_path / "rim.stl")
    warnings = json.loads((tmp_path / "rim" / "out" / "results.json").read_text())["warnings"]
    assert rim_report["solid_area_past_bone_end_mm2"] > 0.01 * solid.area
    assert any("past the end of the bone" in w for w in warnings), warnings
    # A bone that ends where the cartilage does (its faces within 0.3 mm of the solid, a subchondral
    # patch): every ray is there, and no word (the rim's side wall is within the layer's thickness).
    from cartpipe.geometry.closest_point import closest_points_on_mesh

    near = closest_points_on_mesh(femur.triangles_center, solid.vertices, solid.faces).distance < 0.3
    femur.submesh([np.flatnonzero(near)], append=True).export(tmp_path / "patch.stl")
    patch, patch_report, _, _ = run_pipeline(cli, tmp_path / "patch", "mri-thickness.yaml",
                                             folder / "m3_cg_jnt_rhip_fc_wo_gap.stl", tmp_path / "patch.stl")
    assert patch["thickness_rays"] == 8572 and patch_report["solid_area_past_bone_end_mm2"] == 0.0
    warnings = json.loads((tmp_path / "patch" / "out" / "results.json").read_text())["warnings"]
    assert not any("past the end of the bone" in w for w in warnings), warnings


def test_a_ray_past_the_cartilage_edge_is_no_sample_whatever_max_mm(real_data, cli, tmp_path):
    # The Lenhart femur over its subchondral patch: at max_mm 20 nine rays from near the cartilage's
    # edge ran on above the bone and met cartilage lying 1 mm over another part of it, 16.4-19.7 mm
    # on: thickness_max 19.74 mm (5.06 at max_mm 10 to 16), exit 0. They are now off the footprint.
    folder = real_data / "knee-lenhart2015"
    femoral = largest_part(trimesh.load(folder / "combined_tibia_femur_cartilage.stl"))
    femoral.export(tmp_path / "femoral-cartilage.stl")
    figures = {}
    for max_mm in (10, 20, 30):
        results, report, _, _ = run_pipeline(cli, tmp_path / f"max{max_mm}", "thickness.yaml",
                                             tmp_path / "femoral-cartilage.stl",
                                             folder / "lenhart2015-R-femur-subchondral-bone.stl",
                                             "--set", "units=m", "--set", f"max_mm={max_mm}")
        figures[max_mm] = results
        assert report["misses"] <= 0.05 * report["rays"]
    assert figures[10]["thickness_max"] == pytest.approx(5.064, abs=0.01)
    for max_mm in (20, 30):
        for name in ("thickness_max", "thickness_mean", "thickness_median", "thickness_p95"):
            assert figures[max_mm][name] == pytest.approx(figures[10][name], rel=1e-9), name


def test_the_other_joint_surface_exported_with_the_cartilage_and_touching_it_is_named_not_measured(real_data, cli,
                                                                                                 tmp_path):
    # m3's femoral and acetabular cartilage in one file, touching (without gap): 92 femoral rays were
    # lost where the two meet (the exit of one is the entry of the other), and 8 rays from the femur
    # at the femoral cartilage's rim measured the acetabular part (0.45-0.56 mm, in the map), so it
    # was not named as unmeasured. Now the map is the femoral cartilage's alone.
    folder = real_data / "hip-libhip-m3"
    femoral, acetabular = (trimesh.load(folder / f"m3_cg_jnt_rhip_{part}_wo_gap.stl") for part in ("fc", "ac"))
    trimesh.util.concatenate([femoral, acetabular]).export(tmp_path / "both.stl", file_type="stl_ascii")
    alone, _, _, _ = run_pipeline(cli, tmp_path / "alone", "mri-thickness.yaml", folder / "m3_cg_jnt_rhip_fc_wo_gap.stl",
                                  folder / "m3_rfemur_mm.stl")
    both, report, _, _ = run_pipeline(cli, tmp_path, "mri-thickness.yaml", tmp_path / "both.stl",
                                      folder / "m3_rfemur_mm.stl")
    warnings = json.loads((tmp_path / "out" / "results.json").read_text())["warnings"]
    assert report["solid_parts"] == 2
    assert both["thickness_rays"] == alone["thickness_rays"] == 8572
    for name in ("thickness_mean", "thickness_min", "thickness_max", "thickness_median", "thickness_p95"):
        assert both[name] == pytest.approx(alone[name], rel=1e-12), name
    assert any("part 2 of 2" in w and "not measured" in w for w in warnings), warnings
