"""Tests of :func:`cartpipe.geometry.watertight_ray.first_crossings` and libigl's watertight tracer."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cartpipe.geometry.accelerators import SWITCH
from cartpipe.geometry.raycast import ORIGIN_BACKOFF_MM, RayCaster
from cartpipe.geometry.watertight_ray import first_crossings
from tests.geometry.test_raycast import independent_first_hit


def every_face(n_rays, n_faces):
    return np.repeat(np.arange(n_rays), n_faces), np.tile(np.arange(n_faces), n_rays)


def test_generic_rays_match_an_independent_tracer():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=5.0)
    rng = np.random.default_rng(4)
    starts = rng.uniform(-8, 8, (200, 3))
    directions = rng.normal(size=(200, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    face, distance = first_crossings(sphere.vertices, sphere.faces, starts, directions,
                                     *every_face(200, len(sphere.faces)), np.inf, 1e-9)
    truth = independent_first_hit(starts, directions, sphere.vertices, sphere.faces)
    assert np.array_equal(face >= 0, ~np.isnan(truth))
    assert (face >= 0).sum() > 30
    assert np.abs(distance[face >= 0] - truth[face >= 0]).max() < 1e-9
    # Leaving the sphere (starts inside it) is crossing a face along its outward normal.
    leaving = np.einsum("ij,ij->i", sphere.face_normals[face], directions) > 0
    assert np.array_equal(leaving[face >= 0], (np.linalg.norm(starts, axis=1) < 4.9)[face >= 0])


def test_rays_through_every_vertex_and_edge_cross_exactly_once():
    # From the centre of a closed sphere through each vertex and each edge midpoint: every ray
    # leaves the sphere there, at one face of that vertex or edge (never 0 or 2 crossings).
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=5.0)
    targets = np.vstack([sphere.vertices, sphere.vertices[sphere.edges_unique].mean(axis=1)])
    directions = targets / np.linalg.norm(targets, axis=1, keepdims=True)
    starts = np.zeros_like(targets)
    face, distance = first_crossings(sphere.vertices, sphere.faces, starts, directions,
                                     *every_face(len(targets), len(sphere.faces)), np.inf, 1e-9)
    assert (face >= 0).all()
    assert np.allclose(distance, np.linalg.norm(targets, axis=1), rtol=0, atol=1e-12)
    n = len(sphere.vertices)
    assert all(k in sphere.faces[f] for k, f in zip(range(n), face[:n]))
    edge_faces = sphere.faces[face[n:]]
    assert all(set(e) <= set(f) for e, f in zip(sphere.edges_unique, edge_faces))


def test_a_ray_grazing_a_convex_edge_touches_and_goes_on():
    # Along x over the top edge of a unit cube at z = 1: touches the top (leaving) and the side
    # (entering) at once, no crossing. A ray at z = 0.5 enters at x = 0.
    cube = trimesh.creation.box(extents=(1, 1, 1))
    cube.apply_translation((0.5, 0.5, 0.5))
    starts = np.array([[-1.0, 0.5, 1.0], [-1.0, 0.5, 0.5], [-1.0, 1.0, 1.0]])
    directions = np.tile([1.0, 0, 0], (3, 1))
    face, distance = first_crossings(cube.vertices, cube.faces, starts, directions,
                                     *every_face(3, len(cube.faces)), np.inf, 1e-9)
    assert face.tolist()[0] == -1 and face.tolist()[2] == -1
    assert distance[1] == 1.0 and cube.face_normals[face[1]].tolist() == [-1.0, 0.0, 0.0]


@pytest.mark.parametrize("tracer", ["accelerated", "libigl"])
def test_a_ray_through_the_border_of_an_open_surface_hits_it(tracer, monkeypatch):
    # Through each corner and edge midpoint of a lone triangle: the surface includes its
    # border, as Embree's test does (a perturbed ray would pass inside or outside by chance).
    if tracer == "libigl":
        monkeypatch.setenv(SWITCH, "off")
    vertices = np.array([[0.0, 0, 2], [10, 0, 2], [0, 10, 2]])
    faces = np.array([[0, 1, 2]])
    border = np.ones((1, 3), dtype=bool)
    points = np.vstack([vertices, (vertices + np.roll(vertices, -1, axis=0)) / 2]) - [0, 0, 2]
    up = np.tile([0.0, 0, 1], (6, 1))
    face, distance = first_crossings(vertices, faces, points, up, np.arange(6), np.zeros(6, int), np.inf, 1e-9, border)
    assert face.tolist() == [0] * 6 and distance.tolist() == [2.0] * 6
    distance, face = RayCaster(vertices, faces).first_hit(points, up)
    assert face.tolist() == [0] * 6 and np.allclose(distance, 2.0, rtol=0, atol=1e-12)


def test_limit_and_empty_input():
    cube = trimesh.creation.box(extents=(1, 1, 1))
    start, direction = np.array([[-2.0, 0.1, 0.2]]), np.array([[1.0, 0, 0]])
    face, _ = first_crossings(cube.vertices, cube.faces, start, direction, *every_face(1, 12), 1.4, 1e-9)
    assert face.tolist() == [-1]
    face, distance = first_crossings(cube.vertices, cube.faces, start, direction, *every_face(1, 12), 1.6, 1e-9)
    assert distance[0] == pytest.approx(1.5, abs=1e-12)
    face, distance = first_crossings(cube.vertices, cube.faces, start, direction, [], [], 1.6, 1e-9)
    assert face.tolist() == [-1] and distance.tolist() == [np.inf]


@pytest.mark.parametrize("tracer", ["accelerated", "libigl"])
def test_rays_from_a_grid_through_its_own_vertices_and_edges(tracer, monkeypatch):
    # An axis-aligned grid whose rays pass exactly through its vertices and edges, the case
    # where libigl's test slips between faces: every ray hits at the right distance.
    if tracer == "libigl":
        monkeypatch.setenv(SWITCH, "off")
    xs = np.linspace(0.0, 10.0, 11)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    vertices = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 2.0)])
    k = np.arange(100).reshape(10, 10) + np.arange(10)[:, None]
    faces = np.concatenate([np.column_stack([k.ravel(), k.ravel() + 11, k.ravel() + 1]),
                            np.column_stack([k.ravel() + 1, k.ravel() + 11, k.ravel() + 12])])
    # Interior vertices and edge midpoints (at the grid's border a ray may pass either side).
    inner = vertices[(vertices[:, :2] > 0).all(axis=1) & (vertices[:, :2] < 10).all(axis=1), :2]
    points = np.vstack([inner, inner + [0.5, 0.0], inner + [0.0, 0.5], inner + [0.5, 0.5]])
    origins = np.column_stack([points, np.zeros(len(points))])
    up = np.tile([0.0, 0.0, 1.0], (len(origins), 1))
    distance, face = RayCaster(vertices, faces).first_hit(origins, up)
    assert (face >= 0).all() and np.allclose(distance, 2.0, rtol=0, atol=1e-12)
    # From on the grid itself (the backoff puts the start behind it): distance 0, never the far side.
    distance, face = RayCaster(vertices, faces).first_hit(origins + [0, 0, 2.0], up)
    assert (face >= 0).all() and np.abs(distance).max() < 1e-12


def test_libigl_tracer_passes_over_a_touch(monkeypatch):
    # A solid cube; rays along x through its top edge and a top corner only touch it: no hit,
    # as for a ray a hair above it (Embree reports one of the faces touched, at the same
    # distance). A ray along the space diagonal from a corner enters the cube at that corner.
    monkeypatch.setenv(SWITCH, "off")
    cube = trimesh.creation.box(extents=(2, 2, 2))
    caster = RayCaster(cube.vertices, cube.faces)
    origins = np.array([[-3.0, 0.0, 1.0], [-3.0, 1.0, 1.0], [-1.0, -1.0, -1.0], [-3.0, 0.0, 0.5]])
    directions = np.array([[1.0, 0, 0], [1.0, 0, 0], [1 / np.sqrt(3)] * 3, [1.0, 0, 0]])
    distance, face = caster.first_hit(origins, directions, 10.0)
    assert face[:2].tolist() == [-1, -1]
    assert distance[2] == pytest.approx(0.0, abs=1e-12) and cube.face_normals[face[2]] @ directions[2] < 0
    assert distance[3] == pytest.approx(2.0, abs=1e-12) and cube.face_normals[face[3]].tolist() == [-1, 0, 0]


def test_libigl_tracer_matches_the_watertight_test_on_a_real_sized_layer(monkeypatch):
    # Rays from each vertex of a cap along its normals to an offset cap sharing its vertex
    # layout (they pass exactly through the offset cap's vertices): all hit at the offset,
    # except at the border, where a ray through the last vertex may pass outside.
    monkeypatch.setenv(SWITCH, "off")
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=20.0)
    cap = sphere.submesh([np.flatnonzero(sphere.triangles_center[:, 2] > 12.0)], append=True)
    radial = cap.vertices / np.linalg.norm(cap.vertices, axis=1, keepdims=True)
    outer = cap.vertices + 1.5 * radial
    border = cap.edges_sorted[trimesh.grouping.group_rows(cap.edges_sorted, require_count=1)]
    inner = np.setdiff1d(np.arange(len(cap.vertices)), border)
    start = cap.vertices[inner] - ORIGIN_BACKOFF_MM * radial[inner]
    distance, face = RayCaster(outer, cap.faces).first_hit(start, radial[inner])
    assert len(inner) > 400 and (face >= 0).all()
    assert np.allclose(distance, 1.5 + ORIGIN_BACKOFF_MM, rtol=0, atol=1e-9)
