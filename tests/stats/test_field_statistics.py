"""Statistics of a thickness map per region: the vertices of the region's faces, weighted by their areas there."""

import numpy as np

from cartpipe.stats.field_statistics import field_statistics, region_statistics
from tests.conftest import grid_patch


def test_region_statistics_take_each_regions_vertices_and_areas():
    patch = grid_patch(n=8, size=7.0)
    values = patch.vertices[:, 0] + 0.5 * patch.vertices[:, 1]
    values[3] = np.nan
    region = np.where(patch.vertices[patch.faces].mean(axis=1)[:, 0] < 3.0, 1, 2)
    stats = region_statistics(values, patch.vertices, patch.faces, region)
    for label in (1, 2):
        faces = patch.faces[region == label]
        members = sorted(set(faces.ravel().tolist()))  # written out, not the code's own mask
        corner = patch.vertices[faces]
        area = 0.5 * np.linalg.norm(np.cross(corner[:, 1] - corner[:, 0], corner[:, 2] - corner[:, 0]), axis=1)
        weights = np.zeros(patch.n_vertices)
        np.add.at(weights, faces.ravel(), np.repeat(area / 3.0, 3))
        expected = field_statistics(values[members], weights[members])
        assert stats[str(label)] == expected
    # The mesh's cached face areas give the same numbers, bit for bit.
    assert region_statistics(values, patch.vertices, patch.faces, region, face_areas=patch.face_areas) == stats
