"""The two kinds of value that live on the stack: :class:`Mesh` and :class:`Scalar`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import trimesh


@dataclass(frozen=True)
class Scalar:
    """A named number with a unit, e.g. ``Scalar("volume", 1234.5, "mm^3")``.

    Parameters
    ----------
    name : str
        Result name, as reported in the result document.
    value : float
        The number (NaN is allowed and means "not defined for this input").
    unit : str
        Unit string: ``mm``, ``mm^2``, ``mm^3``, ``%``, ``count``, ``1`` (dimensionless)...
    """

    name: str
    value: float
    unit: str

    def __post_init__(self):
        object.__setattr__(self, "value", float(self.value))

    def renamed(self, name: str) -> "Scalar":
        return Scalar(name, self.value, self.unit)

    def as_json(self) -> dict:
        value = self.value if math.isfinite(self.value) else None
        return {"value": value, "unit": self.unit}


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh in millimetres with named per-vertex and per-face fields.

    A Mesh is treated as immutable: kernels return new meshes (see :meth:`replace`,
    :meth:`with_fields`, :meth:`submesh`) and never write into an input's arrays,
    so ``dup`` can push the same object twice safely.

    Parameters
    ----------
    tm : trimesh.Trimesh
        Geometry, in mm. Built with ``process=False`` so vertex order is preserved.
    label : str
        What the mesh is (``cartilage``, ``bone``, ``surface_a``...).
    vertex_fields : dict of str to ndarray
        Arrays of shape (n_vertices,) or (n_vertices, k), e.g. ``distance``.
    face_fields : dict of str to ndarray
        Arrays of shape (n_faces,) or (n_faces, k), e.g. ``region``.
    history : tuple of str
        Provenance: where the mesh came from and every kernel that produced it.
    """

    tm: trimesh.Trimesh
    label: str = "mesh"
    vertex_fields: dict = field(default_factory=dict)
    face_fields: dict = field(default_factory=dict)
    history: tuple = ()

    def __post_init__(self):
        nv, nf = len(self.tm.vertices), len(self.tm.faces)
        for kind, fields, n in (("vertex", self.vertex_fields, nv), ("face", self.face_fields, nf)):
            for name, values in fields.items():
                if len(values) != n:
                    raise ValueError(
                        f"{kind} field {name!r} has {len(values)} rows, mesh {self.label!r} has {n} {kind}s"
                    )

    @classmethod
    def from_arrays(cls, vertices, faces, **kwargs) -> "Mesh":
        """Build a Mesh from (n, 3) vertices and (m, 3) faces without reordering anything."""
        tm = trimesh.Trimesh(
            vertices=np.asarray(vertices, dtype=np.float64),
            faces=np.asarray(faces, dtype=np.int64).reshape(-1, 3),
            process=False,
            validate=False,
        )
        return cls(tm, **kwargs)

    @property
    def vertices(self) -> np.ndarray:
        return self.tm.vertices.view(np.ndarray)

    @property
    def faces(self) -> np.ndarray:
        return self.tm.faces.view(np.ndarray)

    @property
    def n_vertices(self) -> int:
        return len(self.tm.vertices)

    @property
    def n_faces(self) -> int:
        return len(self.tm.faces)

    def replace(self, *, tm=None, label=None, vertex_fields=None, face_fields=None, step=None) -> "Mesh":
        """A new Mesh with some parts swapped; ``step`` is appended to the history."""
        history = self.history + ((step,) if step else ())
        return Mesh(
            tm=self.tm if tm is None else tm,
            label=self.label if label is None else label,
            vertex_fields=dict(self.vertex_fields) if vertex_fields is None else vertex_fields,
            face_fields=dict(self.face_fields) if face_fields is None else face_fields,
            history=history,
        )

    def with_fields(self, *, vertex=None, face=None, step=None) -> "Mesh":
        """A new Mesh with extra (or overwritten) per-vertex / per-face fields."""
        vertex_fields = {**self.vertex_fields, **(vertex or {})}
        face_fields = {**self.face_fields, **(face or {})}
        return self.replace(vertex_fields=vertex_fields, face_fields=face_fields, step=step)

    def submesh(self, face_mask: np.ndarray, *, step=None, return_vertex_index=False):
        """Keep the faces where ``face_mask`` is true, drop unreferenced vertices, carry fields.

        Parameters
        ----------
        face_mask : (n_faces,) bool ndarray
        step : str, optional
            History entry for the new mesh.
        return_vertex_index : bool
            Also return, for every kept vertex, its index in this mesh.

        Returns
        -------
        Mesh, or (Mesh, (k,) int ndarray)
        """
        face_mask = np.asarray(face_mask, dtype=bool)
        kept_faces = self.faces[face_mask]
        kept_vertices = np.unique(kept_faces)
        new_index = np.full(self.n_vertices, -1, dtype=np.int64)
        new_index[kept_vertices] = np.arange(len(kept_vertices))
        tm = trimesh.Trimesh(
            vertices=self.vertices[kept_vertices],
            faces=new_index[kept_faces],
            process=False,
            validate=False,
        )
        vertex_fields = {k: np.asarray(v)[kept_vertices] for k, v in self.vertex_fields.items()}
        face_fields = {k: np.asarray(v)[face_mask] for k, v in self.face_fields.items()}
        mesh = self.replace(tm=tm, vertex_fields=vertex_fields, face_fields=face_fields, step=step)
        return (mesh, kept_vertices) if return_vertex_index else mesh

    def describe(self) -> str:
        return f"{self.label} ({self.n_vertices} vertices, {self.n_faces} faces)"
