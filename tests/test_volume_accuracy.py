"""Volume, areas and mean thickness of synthetic layers against their analytic truth.

The whole chain a user runs (``cartpipe run pipelines/volume.yaml``): load, largest
component, hole filling, exact distances, trimming (Grabner 3.5), stitching (3.6),
volume and 2V / (A1 + A2) (3.7), on ``cartpipe synth layer`` specimens of about 100k
faces per surface (the real knee: tests/test_real_volume.py).
"""

from __future__ import annotations

import numpy as np

from cartpipe.meshio import read_mesh
from cartpipe.apps.synth import SpecimenParams, generate_specimen, load_truth
from cartpipe.geometry.boundary import boundary_loops
from tests.conftest import REPO

VOLUME = REPO / "pipelines" / "volume.yaml"

FACES = 100_000


def specimen(tmp_path, faces=FACES, name="specimen", **options):
    folder = generate_specimen(SpecimenParams.create("layer", faces=faces, **options), tmp_path / name)
    return folder, load_truth(folder)


def measure(cli, folder, d0_mm=2.0, wall_angle_deg=45.0):
    """The volume pipeline's results; ``wall_angle_deg=90`` turns trimming criterion (c) off."""
    document = cli("run", VOLUME, folder / "cartilage.ply", folder / "bone.ply", "--set", f"d0_mm={d0_mm}",
                   "--set", f"wall_angle_deg={wall_angle_deg}", "--json", check_json=True)
    return {name: value["value"] for name, value in document["results"].items()}


def rim_length(folder):
    vertices, faces = read_mesh(folder / "cartilage.ply")
    return max(np.linalg.norm(vertices[loop] - vertices[np.roll(loop, 1)], axis=1).sum()
               for loop in boundary_loops(faces))


def relative_error(value, truth):
    return abs(value / truth - 1.0)


def test_clean_layer_with_overhanging_bone(cli, tmp_path):
    folder, truth = specimen(tmp_path, overhang_mm=1.5, seed=11)
    results = measure(cli, folder)
    assert results["faces_trimmed_extent"] > 0.1 * FACES  # the 1.5 mm bone overhang went
    assert relative_error(results["volume"], truth["cartilage_volume"]) < 0.005
    assert relative_error(results["cartilage_area"], truth["cartilage_area"]) < 0.002
    assert relative_error(results["bone_area"], truth["bone_area"]) < 0.002
    assert relative_error(results["mean_thickness"], truth["mean_thickness_2v"]) < 0.005


def test_tissue_lip_at_the_rim_is_trimmed_back_to_the_volume(cli, tmp_path):
    # Other tissue lifts the rim by 6 mm within 0.3 mm of it: the meshes diverge at the
    # border (Fig. 6b), which appears 6.05 mm thick, and the volume 5 % too large.
    # Trimming to d0 = 2 mm leaves the lip's lowest 2 mm, and the wall criterion that.
    # Half the faces of the other cases (two runs); 100k gives the same errors.
    folder, truth = specimen(tmp_path, faces=FACES // 2, tissue_mm=6.0, tissue_band_mm=0.3, seed=12)
    untrimmed = measure(cli, folder, d0_mm=100.0, wall_angle_deg=90.0)
    results = measure(cli, folder)
    assert untrimmed["faces_trimmed_d0"] == 0 and results["faces_trimmed_d0"] > 0
    assert relative_error(untrimmed["volume"], truth["cartilage_volume"]) > 0.03
    assert relative_error(results["volume"], truth["cartilage_volume"]) < 0.01


def test_tissue_flap_over_an_overhanging_bone_goes_with_the_overhang(cli, tmp_path):
    # Issue #4: a 2.5 mm flap within 0.3 mm of the rim over a bone scanned 1.5 mm past it.
    # The bone's overhang has its closest points on the flap below d0, not on the
    # cartilage border: without the wall criterion it stays (V +3 %, bone area +15 % at
    # 100k faces). The scan cannot see the cartilage under the flap: trimming takes the
    # flap's 0.3 mm width off both surfaces (3-4 % of their areas here), within about half
    # an edge (0.1 mm at 50k faces, 1 % of the areas) at either border.
    options = dict(faces=FACES // 2, overhang_mm=1.5, holes=4, fragments=3, seed=7)
    folder, truth = specimen(tmp_path, tissue_mm=2.5, **options)
    results = measure(cli, folder)
    assert results["faces_trimmed_extent"] > 0.05 * (FACES // 2) and results["faces_trimmed_d0"] > 0
    assert relative_error(results["volume"], truth["cartilage_volume"]) < 0.01
    hidden = 0.3 * rim_length(specimen(tmp_path, name="without-tissue", **options)[0])
    for name in ("cartilage_area", "bone_area"):
        assert abs(results[name] - (truth[name] - hidden)) < 0.01 * truth[name]
