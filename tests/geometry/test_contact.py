"""Contact sides: orientation of closed solids, the facing side, one side measured against a part of the other."""

import numpy as np
import pytest
import trimesh

from cartpipe.geometry.contact import OpposingSurface, contact_against, facing_side, measure_contact, outward_faces
from cartpipe.geometry.input_error import InputError
from cartpipe.geometry.topology import edge_report
from cartpipe.values import Mesh


def boxes(gap=0.005):
    """A 10 x 10 x 1 mm box under a 20 x 20 x 1 mm box, ``gap`` mm apart (both closed, outward)."""
    low = trimesh.creation.box(extents=(10, 10, 1)).subdivide().subdivide()
    high = trimesh.creation.box(extents=(20, 20, 1)).subdivide().subdivide()
    high.apply_translation((0, 0, 1.0 + gap))
    return low, high


def test_outward_faces_reorients_an_inward_solid_and_refuses_mixed_winding():
    low, _ = boxes()
    faces, reoriented = outward_faces(low.vertices, low.faces[:, ::-1], edge_report(low.faces))
    assert reoriented and np.array_equal(faces, low.faces)
    mixed = low.faces.copy()
    mixed[:3] = mixed[:3, ::-1]
    with pytest.raises(InputError, match="inconsistent winding"):
        outward_faces(low.vertices, mixed, edge_report(mixed), what="surface_a 'x'")


def test_facing_side_of_two_boxes_is_the_pair_of_facing_faces():
    low, high = boxes()
    side = facing_side(low.vertices, low.faces, True, high.vertices, high.faces, behind=1.0, reach=2.0)
    # The facing side is the top of the small box: 100 mm^2.
    assert side.closed and side.facing_area == pytest.approx(100.0, rel=1e-12)
    assert np.all(low.triangles_center[side.mask][:, 2] == pytest.approx(0.5))
    assert facing_side(low.vertices, low.faces, False, high.vertices, high.faces, behind=1.0, reach=2.0).mask.all()
    far = high.vertices + [0, 0, 50.0]
    with pytest.raises(InputError, match="faces the other surface"):
        facing_side(low.vertices, low.faces, True, far, high.faces, behind=1.0, reach=2.0)


def test_contact_against_a_part_is_measuring_against_that_submesh():
    low, high = boxes()
    mask_low = facing_side(low.vertices, low.faces, True, high.vertices, high.faces, behind=1.0, reach=2.0).mask
    mask_high = facing_side(high.vertices, high.faces, True, low.vertices, low.faces, behind=1.0, reach=2.0).mask
    result = contact_against(low.vertices, low.faces, mask_low, high.vertices, high.faces, mask_high, eps1=0.01,
                             eps2=1.0)
    kept = Mesh(high.vertices, high.faces).submesh(mask_high)
    reference = measure_contact(low.vertices, low.faces, OpposingSurface(kept.vertices, kept.faces), eps1=0.01,
                                eps2=1.0, face_mask_a=mask_low)
    # B's part is the patch of its bottom over A (its border a 5 mm triangle row coarse): A's rim lies past it.
    assert result.region.area == reference.region.area
    assert 80.0 < result.region.area <= 100.0
    assert np.array_equal(result.gap, reference.gap, equal_nan=True)
    far = high.vertices + [100.0, 0, 0]
    with pytest.raises(InputError, match="do not overlap"):
        contact_against(low.vertices, low.faces, mask_low, far, high.faces, mask_high, eps1=0.01, eps2=1.0)
