"""cartpipe.geometry.trimming.d0: a rim thicker than d0 stays when it is cartilage, tissue standing off goes."""

import numpy as np

from cartpipe.geometry.closest_point import closest_points_on_mesh
from cartpipe.geometry.trimming.d0 import one_sided, thick_border_faces
from cartpipe.geometry.trimming.result import Correspondence
from cartpipe.geometry.trimming.surface import TrimmedSurface
from tests.conftest import grid_patch


def surface_over(vertices, faces, other_vertices, other_faces):
    found = closest_points_on_mesh(vertices, other_vertices, other_faces)
    return TrimmedSurface(vertices, faces, Correspondence(found.distance, found.face, found.point),
                          normal_radius=0.0)


def test_a_parallel_layer_thicker_than_d0_is_two_sided_and_stays():
    bone = grid_patch(n=20, size=10.0)
    cartilage = grid_patch(n=16, size=8.0, z=3.0)
    top = np.array(cartilage.vertices) + [1.0, 1.0, 0.0]
    side = surface_over(top, np.array(cartilage.faces), np.array(bone.vertices), np.array(bone.faces))
    assert not one_sided(side, np.arange(len(top))).any()
    assert not thick_border_faces(side, d0=2.0).any()
    # The paper's rule peels such a border all the way, as no ring within d0 exists.
    assert thick_border_faces(side, d0=2.0, everywhere=True).all()


def test_tissue_rising_steeply_at_the_rim_is_one_sided_and_peeled_from_the_border():
    # A layer 0.5 mm thick whose outer 1 mm rises at ~72 degrees to 3.5 mm (a tissue lip).
    bone = grid_patch(n=40, size=12.0)
    cartilage = grid_patch(n=50, size=10.0)
    v = np.array(cartilage.vertices) + [1.0, 1.0, 0.0]
    to_border = np.minimum.reduce([v[:, 0] - 1, 11 - v[:, 0], v[:, 1] - 1, 11 - v[:, 1]])
    v[:, 2] = 0.5 + 3.0 * np.clip(1.0 - to_border, 0, 1)
    side = surface_over(v, np.array(cartilage.faces), np.array(bone.vertices), np.array(bone.faces))
    lip_top = np.flatnonzero(v[:, 2] > 3.0)
    assert one_sided(side, lip_top).all()
    peeled = thick_border_faces(side, d0=2.0)
    centre = v[np.array(cartilage.faces)].mean(axis=1)
    # The lip beyond d0 goes, the layer inside the ring of vertices within d0 stays.
    assert peeled[centre[:, 2] > 2.6].all()
    assert not peeled[centre[:, 2] < 0.6].any()
