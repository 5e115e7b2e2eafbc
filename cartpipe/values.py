"""The two kinds of value that live on the stack: :class:`Mesh` and :class:`Scalar`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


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


# Facts that depend on the faces alone survive a change of vertex positions (denoise, transform);
# the others are dropped with the old positions.
_FACE_FACTS = frozenset({"edge_table", "edge_report", "face_labels", "boundary_loops", "boundary_vertex_mask"})


def _frozen(array, dtype, columns):
    """A read-only C-contiguous array the caller cannot change behind the mesh's back.

    A read-only input (another mesh's array) is shared; a writeable one is copied, so that
    writing into it later cannot change the mesh under its cached facts.
    """
    shared = isinstance(array, np.ndarray) and not array.flags.writeable
    frozen = np.ascontiguousarray(array, dtype=dtype) if shared else np.array(array, dtype=dtype, order="C")
    frozen = frozen.reshape(-1, columns).view()
    frozen.flags.writeable = False
    return frozen


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh in millimetres with named per-vertex and per-face fields.

    A Mesh is an immutable value of numpy arrays: kernels return new meshes (see
    :meth:`replace`, :meth:`with_fields`, :meth:`submesh`) and never write into an input's
    arrays (``vertices`` and ``faces`` are read-only views), so ``dup`` can push the same
    object twice safely.

    Facts derived from the mesh (its edge table, edge report, components, boundary loops,
    face normals and areas) are computed on first use and kept on the object, so no kernel
    re-derives what an earlier one computed (the model is trimesh's cache). A mesh made by
    :meth:`replace` with the same faces keeps the facts that depend on the faces alone; a
    :meth:`submesh` derives its edge table from its parent's by masking, without a new sort.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
        Positions in mm (stored as float64).
    faces : (m, 3) int ndarray
        Vertex indices of each triangle (stored as int64), in the order given.
    label : str
        What the mesh is (``cartilage``, ``bone``, ``surface_a``...).
    vertex_fields : dict of str to ndarray
        Arrays of shape (n_vertices,) or (n_vertices, k), e.g. ``distance``.
    face_fields : dict of str to ndarray
        Arrays of shape (n_faces,) or (n_faces, k), e.g. ``region``.
    history : tuple of str
        Provenance: where the mesh came from and every kernel that produced it.

    Examples
    --------
    >>> mesh = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], label="patch")
    >>> mesh.edge_report.boundary_edges, round(mesh.area, 3)
    (3, 0.5)
    """

    vertices: np.ndarray
    faces: np.ndarray
    label: str = "mesh"
    vertex_fields: dict = field(default_factory=dict)
    face_fields: dict = field(default_factory=dict)
    history: tuple = ()
    _facts: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "vertices", _frozen(self.vertices, np.float64, 3))
        object.__setattr__(self, "faces", _frozen(self.faces, np.int64, 3))
        nv, nf = len(self.vertices), len(self.faces)
        for kind, fields, n in (("vertex", self.vertex_fields, nv), ("face", self.face_fields, nf)):
            for name, values in fields.items():
                if len(values) != n:
                    raise ValueError(
                        f"{kind} field {name!r} has {len(values)} rows, mesh {self.label!r} has {n} {kind}s"
                    )

    @classmethod
    def from_arrays(cls, vertices, faces, **kwargs) -> "Mesh":
        """Build a Mesh from (n, 3) vertices and (m, 3) faces without reordering anything."""
        return cls(vertices, faces, **kwargs)

    @classmethod
    def from_trimesh(cls, tm, **kwargs) -> "Mesh":
        """A Mesh with the vertices and faces of a ``trimesh.Trimesh`` (for interoperation)."""
        return cls(np.asarray(tm.vertices), np.asarray(tm.faces), **kwargs)

    def to_trimesh(self):
        """A ``trimesh.Trimesh`` copy of the geometry (``process=False``: nothing is reordered)."""
        import trimesh

        return trimesh.Trimesh(vertices=np.array(self.vertices), faces=np.array(self.faces),
                               process=False, validate=False)

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    # --- derived facts, computed once ------------------------------------------------------

    def fact(self, name: str, compute):
        """``compute()``, remembered on this mesh under ``name`` (for facts kernels share).

        Names in ``_FACE_FACTS`` must depend on the faces alone; any other fact may depend on
        the vertex positions too. Results are shared: return read-only arrays.
        """
        facts = self._facts
        if name not in facts:
            facts[name] = compute()
        return facts[name]

    @property
    def edge_table(self):
        """``(edge_of, edges)`` of :func:`cartpipe.geometry.topology.edge_table`, computed once."""
        from cartpipe.geometry.topology import edge_table

        return self.fact("edge_table", lambda: edge_table(self.faces, self.n_vertices))

    @property
    def edge_report(self):
        """The :class:`~cartpipe.geometry.topology.EdgeReport` (boundary, non-manifold, flipped edges)."""
        from cartpipe.geometry.topology import edge_report

        return self.fact("edge_report", lambda: edge_report(self.faces, self.edge_table[0]))

    @property
    def face_labels(self):
        """(m,) int: edge-connected component of every face (pieces touching at a vertex are apart)."""
        from cartpipe.geometry.boundary import edge_connected_face_labels

        return self.fact("face_labels", lambda: edge_connected_face_labels(self.faces, self.edge_table[0]))

    @property
    def boundary_loops(self) -> list:
        """Boundary loops along the face winding (:func:`cartpipe.geometry.boundary.boundary_loops`)."""
        from cartpipe.geometry.boundary import boundary_loops

        return self.fact("boundary_loops", lambda: [_read_only(loop) for loop in
                                                    boundary_loops(self.faces, self.edge_table[0])])

    @property
    def boundary_vertex_mask(self) -> np.ndarray:
        """(n,) bool: vertices on at least one boundary edge."""
        from cartpipe.geometry.topology import boundary_vertex_mask

        def compute():
            mask = boundary_vertex_mask(self.faces, self.n_vertices, self.edge_report)
            mask.flags.writeable = False
            return mask

        return self.fact("boundary_vertex_mask", compute)

    @property
    def face_areas(self) -> np.ndarray:
        """(m,) float: area of every triangle (mm^2)."""
        from cartpipe.geometry.areas import normal_lengths, triangle_areas

        def compute():
            # From the cross products when the mesh holds them (triangle_areas' numbers, bit for bit).
            cross = self._facts.get("face_normal_vectors")
            return _read_only(triangle_areas(self.vertices, self.faces) if cross is None
                              else normal_lengths(cross) / 2.0)

        return self.fact("face_areas", compute)

    @property
    def area(self) -> float:
        """Total surface area (mm^2)."""
        return float(self.face_areas.sum())

    @property
    def face_normal_vectors(self) -> np.ndarray:
        """(m, 3) float: cross product ``(b - a) x (c - a)`` of every triangle, twice its area long.

        Summed at the vertices, these give area-weighted vertex normals.
        """
        from cartpipe.geometry.areas import triangle_normals

        return self.fact("face_normal_vectors", lambda: _read_only(triangle_normals(self.vertices, self.faces)))

    @property
    def face_normals(self) -> np.ndarray:
        """(m, 3) float: unit normal of every triangle, by the winding (zero for degenerate ones)."""
        from cartpipe.geometry.areas import normal_lengths

        def compute():
            normals = self.face_normal_vectors
            length = normal_lengths(normals)[:, None]
            return _read_only(np.divide(normals, length, out=np.zeros_like(normals), where=length > 0))

        return self.fact("face_normals", compute)

    @property
    def vertex_normals(self) -> np.ndarray:
        """(n, 3) float: unit area-weighted vertex normals (the sum of the faces' cross products; zero where unused).

        Kept as the fact ``vertex_normals`` (contact reads them for its gaps and sub-triangle test).

        Examples
        --------
        >>> mesh = Mesh.from_arrays(np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]), label="m")
        >>> mesh.vertex_normals.tolist()[0], mesh.vertex_normals is mesh.vertex_normals
        ([0.0, 0.0, 1.0], True)
        """
        from cartpipe.geometry.vertex_geometry import vertex_normals

        return self.fact("vertex_normals",
                         lambda: _read_only(vertex_normals(self.vertices, self.faces, self.face_normal_vectors)))

    # --- new meshes from this one ------------------------------------------------------------

    def replace(self, *, vertices=None, faces=None, label=None, vertex_fields=None, face_fields=None,
                step=None) -> "Mesh":
        """A new Mesh with some parts swapped; ``step`` is appended to the history.

        Derived facts carry over when they still hold: all of them when neither ``vertices``
        nor ``faces`` is given (or ``faces`` is this mesh's own array), those of the faces alone
        when only ``vertices`` is, with as many vertices.
        """
        history = self.history + ((step,) if step else ())
        faces = None if faces is self.faces else faces
        if faces is not None or (vertices is not None and len(vertices) != self.n_vertices):
            kept = {}
        elif vertices is None:
            kept = self._facts
        else:
            kept = {k: v for k, v in self._facts.items() if k in _FACE_FACTS}
        return Mesh(
            self.vertices if vertices is None else vertices,
            self.faces if faces is None else faces,
            label=self.label if label is None else label,
            vertex_fields=dict(self.vertex_fields) if vertex_fields is None else vertex_fields,
            face_fields=dict(self.face_fields) if face_fields is None else face_fields,
            history=history,
            _facts=dict(kept),
        )

    def with_fields(self, *, vertex=None, face=None, step=None) -> "Mesh":
        """A new Mesh with extra (or overwritten) per-vertex / per-face fields."""
        vertex_fields = {**self.vertex_fields, **(vertex or {})}
        face_fields = {**self.face_fields, **(face or {})}
        return self.replace(vertex_fields=vertex_fields, face_fields=face_fields, step=step)

    def submesh(self, face_mask: np.ndarray, *, step=None, return_vertex_index=False):
        """Keep the faces where ``face_mask`` is true, drop unreferenced vertices, carry fields.

        Kept vertices keep their order, so when this mesh's edge table is known the
        sub-mesh's is derived from it by masking (its edges stay sorted), without a new sort;
        when its face labels are known and whole pieces are kept (``drop_debris``,
        ``largest_component``), the sub-mesh's are theirs renumbered.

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
        used = np.zeros(self.n_vertices, dtype=bool)
        used[kept_faces.ravel()] = True
        kept_vertices = np.flatnonzero(used)
        new_index = np.cumsum(used) - 1
        facts = {}
        if "edge_table" in self._facts:
            edge_of, edges = self._facts["edge_table"]
            kept_rows = edge_of.reshape(3, -1)[:, face_mask].ravel()
            edge_used = np.zeros(len(edges), dtype=bool)
            edge_used[kept_rows] = True
            new_edge = np.cumsum(edge_used) - 1
            facts["edge_table"] = (_read_only(new_edge[kept_rows]), _read_only(new_index[edges[edge_used]]))
        if "face_labels" in self._facts:
            labels = self._facts["face_labels"]
            faces_per_piece = np.bincount(labels)
            kept_per_piece = np.bincount(labels[face_mask], minlength=len(faces_per_piece))
            if np.all((kept_per_piece == 0) | (kept_per_piece == faces_per_piece)):
                # Whole pieces kept stay pieces, in the same order of their first faces: renumbered.
                renumbered = (np.cumsum(kept_per_piece > 0) - 1).astype(labels.dtype)
                facts["face_labels"] = _read_only(renumbered[labels[face_mask]])
        vertex_fields = {k: np.asarray(v)[kept_vertices] for k, v in self.vertex_fields.items()}
        face_fields = {k: np.asarray(v)[face_mask] for k, v in self.face_fields.items()}
        history = self.history + ((step,) if step else ())
        kept_positions, renumbered = _read_only(self.vertices[kept_vertices]), _read_only(new_index[kept_faces])
        mesh = Mesh(kept_positions, renumbered, label=self.label,
                    vertex_fields=vertex_fields, face_fields=face_fields, history=history, _facts=facts)
        return (mesh, kept_vertices) if return_vertex_index else mesh

    def describe(self) -> str:
        return f"{self.label} ({self.n_vertices} vertices, {self.n_faces} faces)"


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array
