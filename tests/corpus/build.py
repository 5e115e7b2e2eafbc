"""The bad-input corpus, generated at test time (no committed binaries).

Every case is a specimen folder with the files a pipeline's inputs bind to:
``cartilage.ply`` + ``bone.ply`` for the two-surface pipelines (volume, thickness)
and ``surface_a.ply`` + ``surface_b.ply`` for contact. A case breaks one file
(or the pair) in one way; the other file stays a clean synthetic scan.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import trimesh

from cartpipe.apps.synth import SpecimenParams, generate_specimen

PLY_HEADER = ("ply\nformat ascii 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n"
              "element face {nf}\nproperty list uchar int vertex_indices\nend_header\n")


def _ascii_ply(vertices, faces) -> str:
    body = "".join(" ".join(repr(float(c)) for c in v) + "\n" for v in vertices)
    body += "".join("3 " + " ".join(str(int(i)) for i in f) + "\n" for f in faces)
    return PLY_HEADER.format(nv=len(vertices), nf=len(faces)) + body


def _export(mesh: trimesh.Trimesh, path: Path):
    path.write_bytes(mesh.export(file_type="ply"))


def _load(path) -> trimesh.Trimesh:
    return trimesh.load(path, process=False)


def clean_pairs(root: Path, faces=4000) -> dict:
    """Clean layer and contact specimens the cases are derived from."""
    layer = generate_specimen(SpecimenParams.create("layer", faces=faces, seed=11, overhang_mm=1.0), root / "_layer")
    contact = generate_specimen(SpecimenParams.create("contact", faces=faces, seed=12), root / "_contact")
    return {"layer": (layer / "cartilage.ply", layer / "bone.ply"),
            "contact": (contact / "surface_a.ply", contact / "surface_b.ply")}


def _break_file(kind: str, good: Path, target: Path):
    """Write a broken version of ``good`` to ``target`` for the single-file cases."""
    mesh = _load(good)
    vertices, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    if kind == "empty":
        target.write_bytes(b"")
    elif kind == "zero_faces":
        target.write_text(_ascii_ply(vertices[:10], []))
    elif kind == "text_named_ply":
        target.write_text("Specimen 17, left talus. Scanned 2026-03-04.\n")
    elif kind == "truncated_binary":
        data = good.read_bytes()
        target.write_bytes(data[: len(data) // 2])
    elif kind in ("nan", "inf"):
        broken = vertices.copy()
        broken[len(broken) // 2] = np.nan if kind == "nan" else np.inf
        target.write_text(_ascii_ply(broken, faces))
    elif kind == "index_out_of_range":
        broken = faces.copy()
        broken[0, 0] = len(vertices) + 5
        target.write_text(_ascii_ply(vertices, broken))
    elif kind == "degenerate_and_duplicate_faces":
        extra = np.array([[faces[0, 0], faces[0, 0], faces[0, 1]]])
        _export(trimesh.Trimesh(vertices, np.vstack([faces, faces[:50], extra]), process=False), target)
    elif kind == "duplicate_vertices":
        # every face gets its own corners, as an unmerged STL export would have
        _export(trimesh.Trimesh(vertices[faces.ravel()], np.arange(faces.size).reshape(-1, 3), process=False), target)
    elif kind == "nonmanifold_edges":
        # a fin on an interior edge: that edge then has three faces
        a, b = mesh.face_adjacency_edges[len(mesh.face_adjacency_edges) // 2]
        fin = np.array([[a, b, len(vertices)]])
        _export(trimesh.Trimesh(np.vstack([vertices, vertices[a] + [0, 0, 3.0]]), np.vstack([faces, fin]),
                                process=False), target)
    elif kind == "nonmanifold_vertex":
        # a small tent that touches the surface at one interior vertex only
        apex = mesh.face_adjacency_edges[len(mesh.face_adjacency_edges) // 2][0]
        tent = vertices[apex] + np.array([[2.0, 0, 3], [0, 2, 3], [-2, 0, 3]])
        n = len(vertices)
        _export(trimesh.Trimesh(np.vstack([vertices, tent]),
                                np.vstack([faces, [[apex, n, n + 1], [apex, n + 1, n + 2]]]), process=False), target)
    elif kind == "flipped_patch":
        centre = vertices[faces].mean(axis=1)
        near = np.linalg.norm(centre - centre.mean(axis=0), axis=1).argsort()[: len(faces) // 20]
        broken = faces.copy()
        broken[near] = broken[near, ::-1]
        _export(trimesh.Trimesh(vertices, broken, process=False), target)
    elif kind == "metres":
        _export(trimesh.Trimesh(vertices / 1000.0, faces, process=False), target)
    elif kind == "one_triangle":
        _export(trimesh.Trimesh(vertices[faces[:1]].reshape(3, 3), [[0, 1, 2]], process=False), target)
    else:
        raise ValueError(kind)


SINGLE_FILE_CASES = ("empty", "zero_faces", "text_named_ply", "truncated_binary", "nan", "inf",
                     "index_out_of_range", "degenerate_and_duplicate_faces", "duplicate_vertices",
                     "nonmanifold_edges", "nonmanifold_vertex", "flipped_patch", "metres", "one_triangle")
PAIR_CASES = ("no_overlap", "swapped")


def build_case(case: str, pair: tuple, folder: Path) -> Path:
    """Write one corpus case (its first file broken, both for ``metres``, or the pair arranged wrongly)."""
    first, second = pair
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(second, folder / second.name)
    if case in SINGLE_FILE_CASES:
        _break_file(case, first, folder / first.name)
        if case == "metres":  # a scanner set to metres exports every file in metres
            _break_file(case, second, folder / second.name)
    elif case == "no_overlap":
        mesh = _load(first)
        _export(trimesh.Trimesh(np.asarray(mesh.vertices) + [500.0, 0, 0], mesh.faces, process=False),
                folder / first.name)
    elif case == "swapped":
        shutil.copy(second, folder / first.name)
        shutil.copy(first, folder / second.name)
    else:
        raise ValueError(case)
    return folder


def write_large_mesh(path: Path, faces=2_000_000) -> Path:
    """A ~2M-face closed surface (memory sanity): a fine latitude-longitude sphere of radius 20 mm, binary PLY."""
    # (icosphere subdivision jumps from 1.3M to 5.2M faces, so a UV sphere hits the size asked for)
    rings = int(np.ceil(np.sqrt(faces / 4))) + 1  # a count x count UV sphere has about 4 count^2 faces
    sphere = trimesh.creation.uv_sphere(radius=20.0, count=[rings, rings])
    path.write_bytes(sphere.export(file_type="ply"))
    return path


__all__ = ["PAIR_CASES", "SINGLE_FILE_CASES", "build_case", "clean_pairs", "write_large_mesh"]
