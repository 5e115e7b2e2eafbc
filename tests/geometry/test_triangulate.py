"""Both Triangle bindings (triangle, meshpy) give the same triangulations, so either may be installed."""

from __future__ import annotations

import sys

import numpy as np
import pytest

import cartpipe
from cartpipe.geometry import triangulate as triangulate_module
from cartpipe.geometry.triangulate import available_binding, triangulate
from cartpipe.apps.synth import SpecimenParams, generate_specimen
from tests.conftest import SYNTHETIC

# triangle has no wheels for CPython 3.14 or Linux aarch64, where pyproject.toml installs
# meshpy alone: there is nothing to compare it with.
pytest.importorskip("triangle", reason="the triangle binding has no wheel for this platform")
# meshpy is in the test extra on every platform: its absence is a broken install, not a skip.
import meshpy.triangle  # noqa: F401


def star_polygon(k=80, seed=0):
    """A counter-clockwise star-shaped polygon with an irregular border."""
    rng = np.random.default_rng(seed)
    angle = np.sort(rng.uniform(0, 2 * np.pi, k))
    radius = 5 + rng.uniform(-1, 1, k)
    return np.c_[radius * np.cos(angle), radius * np.sin(angle)]


@pytest.mark.parametrize("switches", ["pQ", "pYQq28.000000a0.050000000000S4000", "pQq20a0.5"])
def test_bindings_agree_bit_for_bit(switches):
    polygon = star_polygon()
    k = len(polygon)
    segments = np.c_[np.arange(k), (np.arange(k) + 1) % k]
    points_a, triangles_a = triangulate(polygon, segments, switches, binding="triangle")
    points_b, triangles_b = triangulate(polygon, segments, switches, binding="meshpy")
    assert np.array_equal(points_a, points_b) and np.array_equal(triangles_a, triangles_b)
    assert np.array_equal(points_a[:k], polygon)
    # Triangle's triangles are counter-clockwise and cover the polygon exactly
    a, b, c = (points_a[triangles_a[:, i]] for i in range(3))
    doubled = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    shoelace = np.sum(polygon[:, 0] * np.roll(polygon[:, 1], -1) - np.roll(polygon[:, 0], -1) * polygon[:, 1])
    assert np.all(doubled > 0) and doubled.sum() == pytest.approx(shoelace, rel=1e-12)


def test_holes_agree():
    outer = star_polygon(60, seed=1)
    t = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    inner = np.c_[np.cos(t), np.sin(t)]
    points = np.vstack([outer, inner])
    segments = np.vstack([np.c_[np.arange(60), (np.arange(60) + 1) % 60],
                          60 + np.c_[np.arange(24), (np.arange(24) + 1) % 24]])
    results = [triangulate(points, segments, "pQ", holes=[[0.0, 0.0]], binding=b) for b in ("triangle", "meshpy")]
    assert all(np.array_equal(x, y) for x, y in zip(*results))
    centroids = results[0][0][results[0][1]].mean(axis=1)
    assert np.all(np.linalg.norm(centroids, axis=1) > 0.9)  # nothing left inside the hole


def test_the_volume_pipeline_gives_the_same_numbers_with_either(monkeypatch, tmp_path):
    """Synthetic meshing and hole filling both go through Triangle: same files, same results."""
    documents, files = [], []
    for binding in ("triangle", "meshpy"):
        monkeypatch.setattr(triangulate_module, "available_binding", lambda b=binding: b)
        folder = generate_specimen(SpecimenParams.create("layer", faces=4000, seed=3, holes=3), tmp_path / binding)
        files.append([(folder / name).read_bytes() for name in ("cartilage.ply", "bone.ply")])
        documents.append(cartpipe.run("volume", SYNTHETIC / "layer-scan").document)
    assert files[0] == files[1]
    assert documents[0]["results"] == documents[1]["results"]
    assert documents[0]["results"]["cartilage_holes_filled"]["value"] > 0  # fill_holes did triangulate


def test_no_binding_says_how_to_install_one(monkeypatch):
    for module in ("triangle", "meshpy", "meshpy.triangle"):
        monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(ImportError, match="pip install triangle .* or pip install meshpy"):
        available_binding()
