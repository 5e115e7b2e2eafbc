"""part_pairing: which part lies over which, ranked by area, and the pair numbers."""

import numpy as np

from cartpipe.geometry.part_pairing import pair_numbers, pair_parts, parts_by_decreasing_area
from tests.conftest import grid_patch


def two_patches(sizes, gap=5.0, z=0.0):
    """Square patches side by side along x, as one mesh, and the part of every face."""
    vertices, faces, parts, x = [], [], [], 0.0
    for part, size in enumerate(sizes):
        patch = grid_patch(n=8, size=size, z=z)
        faces.append(patch.faces + sum(len(v) for v in vertices))
        vertices.append(patch.vertices + [x, 0, 0])
        parts.append(np.full(patch.n_faces, part))
        x += size + gap
    return np.vstack(vertices), np.vstack(faces), np.concatenate(parts)


def test_each_plateau_pairs_with_the_bone_patch_under_it():
    top = two_patches([10.0, 6.0], z=2.0)
    bone = two_patches([10.0, 6.0])
    flipped = (bone[0], bone[1], 1 - bone[2])  # the bone parts numbered the other way round
    pairing = pair_parts(*top, *flipped)
    assert pairing.partner_1.tolist() == [1, 0] and pairing.partner_2.tolist() == [1, 0]
    assert (pairing.overlap_1.max(axis=1) > 0.5).all()


def test_a_part_over_nothing_stays_unpaired():
    top = two_patches([10.0, 6.0], z=2.0)
    bone = two_patches([10.0])
    assert pair_parts(*top, *bone).partner_1.tolist() == [0, -1]


def test_parts_rank_by_area_and_pairs_number_by_the_first_surface():
    assert parts_by_decreasing_area(np.array([0, 0, 1, 2]), np.array([1.0, 1.0, 5.0, 0.5])).tolist() == [1, 1, 0, 2]
    pair_of_1, pair_of_2 = pair_numbers(np.array([2, -1, 0]), 3)
    assert pair_of_1.tolist() == [0, -1, 1] and pair_of_2.tolist() == [1, -1, 0]
