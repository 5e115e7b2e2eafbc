"""PLY files in numpy: the header parsed in Python, each element's data as one structured array.

The reader takes the layout nearly every exporter writes, binary (either byte order) or
ASCII: a ``vertex`` element of scalar properties including ``x``, ``y``, ``z`` (any PLY
type), then a ``face`` element whose vertex-index list (``vertex_indices`` or
``vertex_index``, any count and index types) holds three corners in every face, with any
scalar properties besides. A binary file is read by one :func:`numpy.frombuffer` per
element, an ASCII one by one :func:`numpy.fromstring`. Any other layout (polygons, tristrips,
texture coordinates, other elements, a header this reader does not recognise, a size that does not
match the header) raises :class:`UnusualPly`, and :func:`cartpipe.meshio.read_mesh` reads
that file through trimesh as before: what this reader returns is what trimesh returns for
the same file, value for value (ASCII values pass through their declared type, as there).

The writer writes what cartpipe saves: binary little-endian, ``float`` x, y, z, optional
``uchar`` red, green, blue, alpha, the fields as scalar properties, and triangles as
``list uchar int vertex_indices`` followed by the face fields (the layout trimesh wrote
before, which plyfile, MeshLab and VTK's vtkPLYReader open). It can also write ASCII and
big-endian files, for tests and for readers that need them.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

# PLY scalar types, with the sized aliases exporters use in the wild (as trimesh accepts them).
PLY_TYPES = {
    "char": "i1", "uchar": "u1", "short": "i2", "ushort": "u2", "int": "i4", "uint": "u4",
    "float": "f4", "double": "f8",
    "int8": "i1", "uint8": "u1", "int16": "i2", "uint16": "u2", "int32": "i4", "uint32": "u4",
    "int64": "i8", "uint64": "u8", "float16": "f2", "float32": "f4", "float64": "f8",
}
# The names written for each numpy type (the PLY 1.0 spelling).
WRITE_TYPES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int", "u4": "uint",
               "f4": "float", "f8": "double"}
FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
INDEX_LISTS = ("vertex_indices", "vertex_index")
COLOR_PROPERTIES = ("red", "green", "blue", "alpha")
# Vertex properties that trimesh reads as texture coordinates, splitting the vertices where they differ.
TEXTURE_COORDINATES = (("texture_u", "texture_v"), ("u", "v"), ("s", "t"))
HEADER_COMMENT = "written by cartpipe"
# The bytes of an ASCII body: token characters, whitespace, and odd bytes (not ASCII, or a
# vertical tab, form feed or separator, which end lines for Python's splitlines, which trimesh
# splits by, but not here: such files are not read here; so is a lone carriage return).
_TOKEN, _SPACE, _ODD = 0, 1, 2
_BYTE_KIND = np.full(256, _ODD, dtype=np.uint8)
_BYTE_KIND[33:127] = _TOKEN
_BYTE_KIND[[9, 10, 13, 32]] = _SPACE


class UnusualPly(Exception):
    """A file outside the layout :func:`parse_ply` reads (it may still be a valid PLY file)."""


class BrokenPly(Exception):
    """A file that cannot be whole: it ends before the data its header declares."""


@dataclass(frozen=True)
class PlyData:
    """The ``vertex`` and ``face`` elements of a PLY file.

    Attributes
    ----------
    vertex : (n,) structured ndarray
        One field per vertex property, in the declared type and byte order.
    face : (m,) structured ndarray
        The index list as a (3,) field under its own name, the count field as
        ``<name>_count``, and one field per scalar face property.
    index_list : str
        Name of the vertex-index list (``vertex_indices`` or ``vertex_index``).
    format : str
        ``ascii``, ``binary_little_endian`` or ``binary_big_endian``.
    comments : tuple of str
        The header's ``comment`` lines, without the keyword.
    """

    vertex: np.ndarray
    face: np.ndarray
    index_list: str
    format: str
    comments: tuple = ()

    @property
    def vertices(self) -> np.ndarray:
        """(n, 3) float64: x, y, z converted from their declared types."""
        vertices = np.empty((len(self.vertex), 3), dtype=np.float64)
        for k, name in enumerate("xyz"):
            vertices[:, k] = self.vertex[name]
        return vertices

    @property
    def faces(self) -> np.ndarray:
        """(m, 3) int64 vertex indices."""
        return self.face[self.index_list].astype(np.int64)


@dataclass(frozen=True)
class _Element:
    name: str
    count: int
    properties: list  # (name, numpy type code) for scalars; (name, count code, index code) for lists


def parse_ply(data: bytes) -> PlyData:
    """Read the vertices and triangles of a PLY file held in memory.

    Parameters
    ----------
    data : bytes
        The whole file.

    Returns
    -------
    PlyData

    Raises
    ------
    UnusualPly
        The file is not in the layout described in the module docstring (or is
        malformed): read it with a general PLY reader.
    BrokenPly
        An ASCII file ends before the vertices and faces its header declares.

    Examples
    --------
    >>> ply = parse_ply(ply_bytes(np.eye(3), [[0, 1, 2]], encoding="ascii"))
    >>> ply.faces.tolist(), ply.vertices[1].tolist()
    ([[0, 1, 2]], [0.0, 1.0, 0.0])
    """
    header, body, encoding, comments = _split_header(data)
    vertex, face = _elements(header)
    endian = FORMATS[encoding]
    index_list = _index_list(face, endian is None)
    if endian is None:
        vertex_data, face_data = _ascii_elements(body, vertex, face, index_list)
    else:
        vertex_type, face_type = _dtype(vertex, endian, index_list), _dtype(face, endian, index_list)
        if len(body) != vertex.count * vertex_type.itemsize + face.count * face_type.itemsize:
            raise UnusualPly("the data size does not match the header with three corners per face")
        vertex_data = np.frombuffer(body, dtype=vertex_type, count=vertex.count)
        face_data = np.frombuffer(body, dtype=face_type, count=face.count,
                                  offset=vertex.count * vertex_type.itemsize)
    if not np.all(face_data[f"{index_list}_count"] == 3):
        raise UnusualPly("not every face is a triangle")
    return PlyData(vertex_data, face_data, index_list, encoding, comments)


def _split_header(data: bytes):
    """(header lines after ``format`` as token lists, data after ``end_header``, format, comments)."""
    first = data.find(b"\n")
    second = data.find(b"\n", first + 1)
    # trimesh reads the format from the second line, whatever the first lines hold.
    format_line = data[first + 1:second].split() if first >= 0 and second >= 0 else []
    if data[:first].rstrip(b"\r") != b"ply" or len(format_line) != 3 or format_line[0] != b"format" \
            or format_line[1].decode("latin-1") not in FORMATS or format_line[2] != b"1.0":
        raise UnusualPly("the header does not start with 'ply' and a PLY 1.0 format line")
    lines, comments, position = [], [], second + 1
    while True:
        end = data.find(b"\n", position)
        if end < 0:
            raise UnusualPly("no end_header line")
        raw = data[position:end].rstrip(b"\r")
        position = end + 1
        tokens = raw.split()
        if b"end_header" in tokens:  # trimesh ends the header at any line holding the word
            if tokens != [b"end_header"]:
                raise UnusualPly("end_header on a line with other words")
            break
        if tokens[:1] in ([b"comment"], [b"obj_info"]):
            if b"texturefile" in raw.lower():
                raise UnusualPly("a texture file")
            if tokens[0] == b"comment":
                comments.append(raw[len(b"comment"):].strip().decode("latin-1"))
            continue
        if not tokens or not raw.isascii():
            raise UnusualPly("a header line this reader does not know")
        lines.append([token.decode("ascii") for token in tokens])
    return lines, data[position:], format_line[1].decode("ascii"), tuple(comments)


def _elements(header):
    """The ``vertex`` and ``face`` elements of the header, refusing any other layout."""
    elements = []
    for tokens in header:
        if tokens[0] == "element" and len(tokens) == 3 and tokens[2].isdigit():
            elements.append(_Element(tokens[1], int(tokens[2]), []))
        elif tokens[0] == "property" and elements and len(tokens) == 3 and tokens[1] in PLY_TYPES:
            elements[-1].properties.append((tokens[2], PLY_TYPES[tokens[1]]))
        elif (tokens[0] == "property" and elements and len(tokens) == 5 and tokens[1] == "list"
              and tokens[2] in PLY_TYPES and tokens[3] in PLY_TYPES):
            elements[-1].properties.append((tokens[4], PLY_TYPES[tokens[2]], PLY_TYPES[tokens[3]]))
        else:
            raise UnusualPly(f"header line {' '.join(tokens)!r}")
    if [e.name for e in elements] != ["vertex", "face"] or not all(e.count for e in elements):
        raise UnusualPly("not one vertex element followed by one face element")
    vertex, face = elements
    names = [p[0] for p in vertex.properties]
    if any(len(p) != 2 for p in vertex.properties) or not {"x", "y", "z"} <= set(names):
        raise UnusualPly("vertex lists, or no x, y, z")
    if any(set(pair) <= set(names) for pair in TEXTURE_COORDINATES):
        raise UnusualPly("texture coordinates (trimesh splits the vertices at their seams)")
    face_names = [p[0] for p in face.properties]
    if len(set(names)) != len(names) or len(set(face_names)) != len(face_names) \
            or {f"{name}_count" for name in face_names} & set(face_names):
        raise UnusualPly("repeated property names")
    return vertex, face


def _index_list(face: _Element, ascii: bool) -> str:
    """The name of the face's vertex-index list (the only list of the face element).

    Named ``vertex_indices`` or ``vertex_index``, or by any name when it is the face's only
    property of a binary file: trimesh takes exactly those (and refuses the others).
    """
    lists = [p for p in face.properties if len(p) == 3]
    scalars = {p[0] for p in face.properties if len(p) == 2}
    if len(lists) != 1 or scalars & set(INDEX_LISTS) or \
            (lists[0][0] not in INDEX_LISTS and (scalars or ascii)):
        raise UnusualPly("face lists other than one vertex-index list")
    return lists[0][0]


def _dtype(element: _Element, endian: str, index_list: str) -> np.dtype:
    fields = []
    for prop in element.properties:
        if len(prop) == 2:
            fields.append((prop[0], endian + prop[1]))
        else:
            fields += [(f"{index_list}_count", endian + prop[1]), (index_list, endian + prop[2], (3,))]
    return np.dtype(fields)


def _ascii_elements(body: bytes, vertex: _Element, face: _Element, index_list: str):
    """The two elements of an ASCII body: one row a line, the values through their declared types."""
    vertex_columns = len(vertex.properties)
    face_columns = len(face.properties) + 3
    rows = _tokens_per_line(body)
    if np.count_nonzero(rows) < vertex.count + face.count:
        # trimesh would read the lines there are, and a truncated export would pass as a smaller mesh.
        raise BrokenPly(f"the file ends after {np.count_nonzero(rows)} lines of data, before the {vertex.count} "
                        f"vertices and {face.count} faces its header declares")
    expected = np.concatenate([np.full(vertex.count, vertex_columns), np.full(face.count, face_columns)])
    if len(rows) < len(expected) or not np.array_equal(rows[:len(expected)], expected) \
            or rows[len(expected):].any():
        raise UnusualPly("the lines do not hold one vertex or one triangle each")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # older numpy warns on a token it cannot parse
            values = np.fromstring(body, dtype=np.float64, sep=" ")
    except ValueError:  # newer numpy raises
        raise UnusualPly("a value that is not a number") from None
    if len(values) != int(expected.sum()):
        raise UnusualPly("a value that is not a number")
    table = values[:vertex.count * vertex_columns].reshape(vertex.count, vertex_columns)
    vertex_data = np.empty(vertex.count, dtype=_dtype(vertex, "=", index_list))
    for k, (name, _) in enumerate(vertex.properties):
        vertex_data[name] = table[:, k]  # float64 -> declared type, as trimesh casts each column
    table = values[vertex.count * vertex_columns:].reshape(face.count, face_columns)
    face_data = np.empty(face.count, dtype=_dtype(face, "=", index_list))
    column = 0
    for prop in face.properties:
        if len(prop) == 2:
            face_data[prop[0]] = table[:, column]
            column += 1
        else:
            face_data[f"{index_list}_count"] = table[:, column]
            face_data[index_list] = table[:, column + 1:column + 4]
            column += 4
    return vertex_data, face_data


def _tokens_per_line(body: bytes) -> np.ndarray:
    """Number of whitespace-separated tokens on each ``\\n``-ended line of an ASCII body."""
    text = np.frombuffer(body, dtype=np.uint8)
    if text.size == 0:
        return np.zeros(0, dtype=np.int64)
    kind = _BYTE_KIND[text]
    if (kind == _ODD).any() or body.count(b"\r") != body.count(b"\r\n"):
        raise UnusualPly("bytes that are not plain ASCII lines")
    space = kind == _SPACE
    starts = np.flatnonzero(space[:-1] & ~space[1:]) + 1
    if not space[0]:
        starts = np.concatenate([[0], starts])
    line_ends = np.append(np.flatnonzero(text == 10), len(text))
    return np.diff(np.searchsorted(starts, line_ends), prepend=0)


def ply_bytes(vertices, faces, vertex_properties=(), face_properties=(), colors=None, *,
              encoding="binary_little_endian", comment=HEADER_COMMENT) -> bytes:
    """A PLY file of a triangle mesh with scalar properties on its vertices and faces.

    Parameters
    ----------
    vertices : (n, 3) float ndarray
        Written as ``float`` x, y, z.
    faces : (m, 3) int ndarray
        Written as ``list uchar int vertex_indices``.
    vertex_properties, face_properties : sequence of (str, (n,) or (m,) ndarray)
        Scalar properties in order, each of a type PLY names (int8..uint32, float32,
        float64); see :func:`cartpipe.meshio.portable_field`.
    colors : (n, 4) uint8 ndarray, optional
        RGBA, written as ``uchar red, green, blue, alpha`` after z.
    encoding : {"binary_little_endian", "binary_big_endian", "ascii"}
    comment : str or None
        One ``comment`` line after the format line.

    Returns
    -------
    bytes

    Raises
    ------
    ValueError
        A property name that is empty, holds whitespace, or is used twice in an element;
        a type PLY has no name for.

    Examples
    --------
    >>> text = ply_bytes(np.eye(3), [[0, 1, 2]], [("depth", np.zeros(3))], encoding="ascii").decode()
    >>> text.splitlines()[-4:]
    ['1.0 0.0 0.0 0.0', '0.0 1.0 0.0 0.0', '0.0 0.0 1.0 0.0', '3 0 1 2']
    """
    vertices = np.asarray(vertices).reshape(-1, 3)
    faces = np.asarray(faces).reshape(-1, 3)
    vertex_columns = [("x", vertices[:, 0], "f4"), ("y", vertices[:, 1], "f4"), ("z", vertices[:, 2], "f4")]
    if colors is not None:
        colors = np.asarray(colors)
        vertex_columns += [(name, colors[:, k], "u1") for k, name in enumerate(COLOR_PROPERTIES)]
    vertex_columns += [(name, np.asarray(values), _type_code(name, values)) for name, values in vertex_properties]
    face_columns = [(name, np.asarray(values), _type_code(name, values)) for name, values in face_properties]
    for columns, reserved in ((vertex_columns, ()), (face_columns, INDEX_LISTS[:1])):
        names = [name for name, _, _ in columns] + list(reserved)
        bad = [name for name in names if not name or not name.isascii() or any(c.isspace() for c in name)]
        repeated = sorted({name for name in names if names.count(name) > 1})
        if bad or repeated:
            raise ValueError(f"PLY property names must be single words used once per element: {bad or repeated}")
    header = ["ply", f"format {encoding} 1.0"] + ([f"comment {comment}"] if comment else [])
    header += [f"element vertex {len(vertices)}"]
    header += [f"property {WRITE_TYPES[code]} {name}" for name, _, code in vertex_columns]
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    header += [f"property {WRITE_TYPES[code]} {name}" for name, _, code in face_columns]
    header = ("\n".join(header + ["end_header"]) + "\n").encode("ascii")
    face_columns = [("vertex_indices_count", np.full(len(faces), 3), "u1"), ("vertex_indices", faces, "i4")] \
        + face_columns
    if encoding == "ascii":
        return header + _ascii_rows(vertex_columns) + _ascii_rows(face_columns)
    endian = FORMATS[encoding]
    parts = [header]
    for columns, n in ((vertex_columns, len(vertices)), (face_columns, len(faces))):
        packed = np.empty(n, dtype=[(name, endian + code, values.shape[1:]) for name, values, code in columns])
        for name, values, _ in columns:
            packed[name] = values
        parts.append(packed.tobytes())
    return b"".join(parts)


def _type_code(name, values) -> str:
    code = np.asarray(values).dtype.str[1:]
    if code not in WRITE_TYPES:
        raise ValueError(f"property {name!r} has type {np.asarray(values).dtype}, which PLY files do not name")
    return code


def _ascii_rows(columns) -> bytes:
    """Lines of space-separated values, each as numpy prints it (the shortest text that reads back exactly)."""
    cells = []
    for _, values, code in columns:
        values = values.astype(code).reshape(len(values), -1)
        cells += [column.astype(str) for column in values.T]
    lines = cells[0]
    for column in cells[1:]:
        lines = np.char.add(np.char.add(lines, " "), column)
    return "".join(np.char.add(lines, "\n").tolist()).encode("ascii") if len(lines) else b""
