"""Cartilage volume on real joints (Lenhart et al. 2015 knee, metres): the d0 rule.

The default trimming must measure the whole layer of a real knee, whose rim is up to
~3 mm thick, and the paper's rule (every border beyond d0 = 2 mm peeled) must stop
instead of publishing a fraction of it. References are computed here independently of
cartpipe: meshes read by trimesh, components by scipy, exact point-to-triangle
distances by libigl (cartpipe's exact distances come from fcpw).
"""

from __future__ import annotations

import json

import igl
import numpy as np
import pytest
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from tests.conftest import REPO

VOLUME = REPO / "pipelines" / "volume.yaml"


def knee(real_data, name):
    mesh = trimesh.load(real_data / "knee-lenhart2015" / name, process=True)  # merges the STL's vertices
    mesh.apply_scale(1000.0)
    return mesh


def pieces(mesh):
    """Edge-connected pieces of a mesh, largest first."""
    adjacency = mesh.face_adjacency
    graph = coo_matrix((np.ones(len(adjacency)), (adjacency[:, 0], adjacency[:, 1])),
                       shape=(len(mesh.faces), len(mesh.faces)))
    _, label = connected_components(graph, directed=False)
    order = np.argsort(-np.bincount(label))
    return [mesh.submesh([np.flatnonzero(label == piece)], append=True) for piece in order]


def quadrature_volume(cartilage, bone):
    """Volume between two facing surfaces: the mean of both one-sided thickness quadratures.

    From each surface: the exact distance of every vertex to the other surface, and the
    sum over faces of area x mean corner distance, over the faces whose three corners
    have their closest point inside the other surface (not on its border: beyond the
    border the layer does not continue, Grabner's Fig. 6a). The two one-sided sums
    differ by the layer's curvature term (+-H t^2 per area); their mean is exact to
    second order in the thickness.
    """
    total = 0.0
    for side, other in ((cartilage, bone), (bone, cartilage)):
        squared, _, closest = igl.point_mesh_squared_distance(side.vertices, other.vertices,
                                                              other.faces.astype(np.int64))
        edges, uses = np.unique(np.sort(other.edges, axis=1), axis=0, return_counts=True)
        to_border, _, _ = igl.point_mesh_squared_distance(closest, other.vertices, edges[uses == 1].astype(np.int64))
        inside = np.sqrt(to_border) > 1e-6
        faces = side.faces[inside[side.faces].all(axis=1)]
        total += (trimesh.triangles.area(side.vertices[faces]) * np.sqrt(squared)[faces].mean(axis=1)).sum()
    return total / 2.0


def volume_run(cli, cartilage, bone, *settings, units="m"):
    sets = [arg for setting in (f"units={units}", *settings) for arg in ("--set", setting)]
    return cli("run", VOLUME, cartilage, bone, *sets, "--json")


def results(completed):
    assert completed.returncode == 0, completed.stderr
    return {name: value["value"] for name, value in json.loads(completed.stdout)["results"].items()}


def test_femur_defaults_measure_the_whole_layer(cli, real_data):
    # Femoral cartilage (largest piece of the combined file) over the femur's subchondral
    # bone. Its rim is up to ~3 mm thick, looking as thick from the bone: d0 = 2 mm trims
    # nothing by default, as d0 = 4 mm does not (2590 mm^3 with the paper's rule instead).
    folder = real_data / "knee-lenhart2015"
    cartilage, bone = folder / "combined_tibia_femur_cartilage.stl", folder / "lenhart2015-R-femur-subchondral-bone.stl"
    default, wide = results(volume_run(cli, cartilage, bone)), results(volume_run(cli, cartilage, bone, "d0_mm=4"))
    assert default["faces_trimmed_d0"] == wide["faces_trimmed_d0"] == 0
    assert default["cartilage_trimmed_percent"] < 20.0 and default["bone_trimmed_percent"] < 20.0
    assert abs(default["volume"] / wide["volume"] - 1.0) < 0.02
    reference = quadrature_volume(pieces(knee(real_data, cartilage.name))[0], knee(real_data, bone.name))
    # 11137 mm^3 by quadrature, 11136.7 by the pipeline (its rim closed by stitching, both
    # surfaces denoised); the paper's rule gives 2590.
    assert abs(default["volume"] / reference - 1.0) < 0.02
    assert 1.5 < default["mean_thickness"] < 2.5


def test_papers_d0_rule_on_the_femur_stops_with_the_figures(cli, real_data):
    folder = real_data / "knee-lenhart2015"
    completed = volume_run(cli, folder / "combined_tibia_femur_cartilage.stl",
                           folder / "lenhart2015-R-femur-subchondral-bone.stl", "d0_everywhere=true")
    assert completed.returncode == 2
    message = completed.stderr
    assert "removed" in message and "% of 'cartilage'" in message and "limit 20 %" in message
    assert "raise d0_mm" in message and "max_trimmed_percent=100" in message
    allowed = results(volume_run(cli, folder / "combined_tibia_femur_cartilage.stl",
                                 folder / "lenhart2015-R-femur-subchondral-bone.stl", "d0_everywhere=true",
                                 "max_trimmed_percent=100"))
    assert allowed["cartilage_trimmed_percent"] > 50.0  # the figure batch shows in its table


@pytest.fixture
def plateaus(real_data, tmp_path):
    """The two tibial plateaus, each with the bone patch under it, as PLY files in mm."""
    cartilage = pieces(knee(real_data, "lenhart2015-R-tibia-cartilage.stl"))[:2]
    bone = pieces(knee(real_data, "lenhart2015-R-tibia-subchondral-bone.stl"))[:2]
    pairs = []
    for index, part in enumerate(cartilage):
        under = min(bone, key=lambda patch: cKDTree(patch.vertices).query(part.vertices)[0].mean())
        folder = tmp_path / f"plateau{index}"
        folder.mkdir()
        part.export(folder / "cartilage.ply")
        under.export(folder / "bone.ply")
        pairs.append((folder, part, under))
    return pairs


def test_each_tibial_plateau_keeps_its_thick_rim(cli, plateaus):
    # One plateau's rim is up to 3.2 mm thick (347 mm^3 instead of 1407 with the paper's rule).
    for folder, cartilage, bone in plateaus:
        files = (folder / "cartilage.ply", folder / "bone.ply")
        default = results(volume_run(cli, *files, units="mm"))
        wide = results(volume_run(cli, *files, "d0_mm=4", units="mm"))
        assert abs(default["volume"] / wide["volume"] - 1.0) < 0.02
        # By quadrature 1398 and 1013 mm^3; the pipeline 1407 and 1016.
        assert abs(default["volume"] / quadrature_volume(cartilage, bone) - 1.0) < 0.02


def test_denoise_study_pairs_the_tibial_plateaus_as_volume_does(cli, real_data):
    # It took the largest part of each file, one plateau's cartilage over the other plateau's
    # bone, and stopped blaming the registration; it is the volume pipeline, with its parts.
    folder = real_data / "knee-lenhart2015"
    cartilage, bone = folder / "lenhart2015-R-tibia-cartilage.stl", folder / "lenhart2015-R-tibia-subchondral-bone.stl"
    study = cli("run", REPO / "pipelines" / "denoise-study.yaml", cartilage, bone, "--set", "units=m",
                "--set", "iterations=3", "--json")
    assert results(study)["volume"] == pytest.approx(results(volume_run(cli, cartilage, bone))["volume"], rel=1e-12)
