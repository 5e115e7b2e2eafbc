"""Tests of :class:`cartpipe.geometry.raycast.RayCaster` on both tracers (Embree where installed, libigl)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cartpipe.geometry.accelerators import SWITCH, optional_module
from cartpipe.geometry.raycast import ORIGIN_BACKOFF_MM, RayCaster
from cartpipe.synth import SpecimenParams, generate_specimen


@pytest.fixture(scope="module")
def layer(tmp_path_factory):
    params = SpecimenParams.create("layer", faces=8000, seed=2, noise_mm=0.03, holes=1)
    folder = generate_specimen(params, tmp_path_factory.mktemp("layer"))
    return [trimesh.load(folder / f"{name}.ply", process=False) for name in ("cartilage", "bone")]


def independent_first_hit(origins, directions, vertices, faces):
    """First hit by Moller-Trumbore over every triangle (float64, no tree), NaN for a miss."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    e1, e2 = b - a, c - a
    result = np.full(len(origins), np.nan)
    for k, (o, d) in enumerate(zip(origins, directions)):
        h = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, h)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = o - a
            u = np.einsum("ij,ij->i", s, h) / det
            q = np.cross(s, e1)
            v = (q @ d) / det
            t = np.einsum("ij,ij->i", e2, q) / det
        ok = (np.abs(det) > 1e-14) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0)
        if ok.any():
            result[k] = t[ok].min()
    return result


def test_both_tracers_agree_with_an_independent_tracer(layer, monkeypatch):
    cartilage, bone = layer
    origins, directions = np.asarray(cartilage.vertices), -np.asarray(cartilage.vertex_normals)
    rows = np.random.default_rng(3).choice(len(origins), 300, replace=False)
    truth = independent_first_hit(origins[rows] - ORIGIN_BACKOFF_MM * directions[rows], directions[rows],
                                  np.asarray(bone.vertices), np.asarray(bone.faces)) - ORIGIN_BACKOFF_MM
    results = {}
    for tracer in ("accelerated", "libigl"):
        if tracer == "libigl":
            monkeypatch.setenv(SWITCH, "off")
        elif optional_module("embreex") is None:
            continue  # no embreex wheel on this platform: libigl is what runs here
        caster = RayCaster(bone.vertices, bone.faces)
        results[tracer] = caster.first_hit(origins, directions)
        distance, _ = results[tracer]
        assert np.array_equal(np.isnan(distance[rows]), np.isnan(truth))
        hit = ~np.isnan(truth)
        assert hit.mean() > 0.9
        assert np.abs(distance[rows][hit] - np.maximum(truth[hit], 0)).max() < 1e-9
    if len(results) == 2:
        (d_e, f_e), (d_i, f_i) = results["accelerated"], results["libigl"]
        assert np.array_equal(f_e >= 0, f_i >= 0)
        both = f_e >= 0
        # Different faces only at shared edges, where the distances are the same.
        assert np.abs(d_e[both] - d_i[both]).max() < 1e-9


def test_libigl_tracer_respects_the_limit_and_the_backoff(monkeypatch):
    monkeypatch.setenv(SWITCH, "off")
    caster = RayCaster(np.array([[0.0, 0, 1], [1, 0, 1], [0, 1, 1]]), np.array([[0, 1, 2]]))
    origins = np.array([[0.2, 0.2, 0.0], [0.2, 0.2, 0.0], [0.2, 0.2, 1.0], [0.2, 0.2, 1.5], [2.0, 2.0, 0.0]])
    distance, face = caster.first_hit(origins, np.tile([0.0, 0, 1], (5, 1)), max_distance=1.0)
    assert face.tolist() == [0, 0, 0, -1, -1]
    assert distance[:3] == pytest.approx([1.0, 1.0, 0.0], abs=1e-12)
    assert np.isnan(distance[3:]).all()
    distance, face = caster.first_hit(origins[:1], np.array([[0.0, 0, 1]]), max_distance=0.999)
    assert face.tolist() == [-1] and np.isnan(distance).all()
