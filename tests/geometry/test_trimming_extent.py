"""cartpipe.geometry.trimming.extent: criterion (a) from the closest points, without a nearest-vertex search."""

import numpy as np
import pytest

from cartpipe.geometry.trimming.extent import extent_faces
from cartpipe.geometry.trimming.surface import TrimmedSurface


def plate(x_cells, y_cells, spacing, z=0.0):
    """A flat grid of ``x_cells`` x ``y_cells`` squares (two triangles each) at height ``z``."""
    x, y = np.meshgrid(np.arange(x_cells + 1) * spacing, np.arange(y_cells + 1) * spacing, indexing="ij")
    vertices = np.c_[x.ravel(), y.ravel(), np.full(x.size, z)]
    rows = y_cells + 1
    a = (np.arange(x_cells)[:, None] * rows + np.arange(y_cells)).ravel()
    return vertices, np.r_[np.c_[a, a + rows, a + rows + 1], np.c_[a, a + rows + 1, a + 1]]


@pytest.mark.parametrize("spacing", [0.35, 0.4])
def test_a_face_goes_when_its_centroid_lies_beyond_the_other_border(spacing):
    # Bone 0.5 mm squares over [0, 4]^2; cartilage squares of `spacing` over x in
    # [0, 6 spacing] (2.1 or 2.4 mm; y past the bone on both sides), 0.5 mm above it. The
    # bone column x in [2.0, 2.5] straddles the cartilage border: its corners at x = 2.0
    # have their closest point inside the cartilage, on a face whose nearest corner is on
    # the border at 2.1 mm and not at 2.4 mm. Either way a bone face goes exactly when its
    # centroid lies beyond the border, so the bone is cut back to within half a face of it.
    bone_v, bone_f = plate(8, 8, 0.5)
    cart_v, cart_f = plate(6, int(np.ceil(4.4 / spacing)), spacing, z=0.5)
    cart_v -= [0.0, 0.2, 0.0]
    cartilage = TrimmedSurface.facing(cart_v, cart_f, bone_v, bone_f)
    bone = TrimmedSurface.facing(bone_v, bone_f, cart_v, cart_f)
    centre_x = bone_v[bone_f].mean(axis=1)[:, 0]
    assert np.array_equal(extent_faces(bone, cartilage), centre_x > 6 * spacing)
    # The same rule the other way: the cartilage goes where it hangs past the bone in y.
    centre_y = cart_v[cart_f].mean(axis=1)[:, 1]
    assert np.array_equal(extent_faces(cartilage, bone), (centre_y < 0.0) | (centre_y > 4.0))


def test_only_the_candidate_faces_are_judged():
    bone_v, bone_f = plate(8, 8, 0.5)
    cart_v, cart_f = plate(4, 8, 0.5, z=0.5)
    cartilage = TrimmedSurface.facing(cart_v, cart_f, bone_v, bone_f)
    bone = TrimmedSurface.facing(bone_v, bone_f, cart_v, cart_f)
    centre_x = bone_v[bone_f].mean(axis=1)[:, 0]
    assert np.array_equal(extent_faces(bone, cartilage), centre_x > 2.0)
    # Judged among the outer columns only, the pieces they form still reach the border.
    outer = centre_x > 3.0
    assert np.array_equal(extent_faces(bone, cartilage, outer), outer)
