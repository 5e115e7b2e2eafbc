"""Reading and writing mesh files, with clear errors and atomic writes.

PLY and STL files are read in numpy (:mod:`cartpipe.plyio`, :mod:`cartpipe.stlio`) and PLY
files written in numpy, so a pipeline on PLY or STL files never imports trimesh; a file in a
rarer layout (PLY polygons, texture lists or other elements, an STL of several solids) is
read through trimesh, as are OBJ and OFF. OpenInventor ASCII (``.iv``, the ATOS
scanner export used by Grabner et al. 2007) has its own reader because trimesh has none.
VTK XML PolyData (``.vtp``, what ParaView, 3D Slicer and pymskt read with every field)
has a small writer here: one XML file, arrays base64-encoded inline.
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
import io
import os
import re
import tempfile
from pathlib import Path

import numpy as np

from cartpipe.errors import MeshFileError

READ_FORMATS = (".ply", ".stl", ".obj", ".off", ".iv")
WRITE_FORMATS = (".ply", ".vtp", ".stl", ".obj", ".off")
# No scan of a joint reaches this far from its origin in mm or m; 1e30 or 1e300 is a broken
# export, and closest-point searches (float32 inside) cannot work at such magnitudes.
MAX_COORDINATE = 1e7
# A stored coordinate type (float32 in every binary STL) may round by at most this share of the median edge:
# each vertex is then within 2.5 % of an edge of where it was scanned (0.009 mm on a 0.36 mm
# mesh, under half a structured-light scanner's noise) and the area is off by under 0.05 %.
# The real joints of ../shared/real-data round by at most 0.007 % of an edge.
ROUNDING_SHARE = 0.05
REEXPORT_HINT = "re-export the scan as a triangulated PLY or STL, and check the copy is complete (file size)"
CORRUPT_HINT = "the file is corrupt: re-export it from the scanner or segmentation software"


def check_input_file(path, what=None):
    """Refuse a path that is not a readable regular file, saying what it is instead.

    Raises
    ------
    MeshFileError
        Missing, a broken symlink, a symlink loop, a folder, a FIFO or device, unreadable.
    """
    import errno
    import stat

    path = Path(path)
    hint = "check the path or the input glob"
    if "\x00" in str(path):
        raise MeshFileError("the file name contains a NUL byte", file=repr(str(path)), step=what, hint=hint)
    try:
        info = os.stat(path)
    except FileNotFoundError:
        if os.path.islink(path):
            raise MeshFileError(f"is a broken symlink (to {os.readlink(path)})", file=path, step=what,
                                hint=hint) from None
        raise MeshFileError("file not found", file=path, step=what, hint=hint) from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise MeshFileError("is a symlink loop", file=path, step=what, hint="point the link at a mesh file")
        raise MeshFileError(f"cannot open: {exc.strerror}", file=path, step=what, hint=hint) from None
    if stat.S_ISDIR(info.st_mode):
        raise MeshFileError("is a folder, not a mesh file", file=path, step=what,
                            hint="name a mesh file, or pass a specimen folder as the only input")
    if not stat.S_ISREG(info.st_mode):
        raise MeshFileError("is not a regular file (a pipe or a device?)", file=path, step=what,
                            hint="copy the mesh to a file first")
    if not os.access(path, os.R_OK):
        raise MeshFileError("permission denied", file=path, step=what, hint="make the file readable (chmod +r)")


def file_sha256(path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def read_mesh(path):
    """Read a triangle mesh file.

    Parameters
    ----------
    path : str or Path
        ``.ply`` (ASCII or binary), ``.stl`` (ASCII or binary), ``.obj``, ``.off`` or ``.iv``.

    Returns
    -------
    vertices : (n, 3) float64 ndarray
    faces : (m, 3) int64 ndarray
        Polygons are fan-triangulated. STL facets are joined at identical vertex
        positions (STL stores no shared vertices); other formats keep their vertex order.

    Raises
    ------
    MeshFileError
        Missing, empty, unreadable, face-less, NaN/Inf or out-of-range files, naming the file.
    """
    vertices, faces, _ = _read_mesh(path)
    return vertices, faces


def _read_mesh(path):
    """:func:`read_mesh`, and the parsed PLY (:class:`cartpipe.plyio.PlyData`) when numpy read one, else None."""
    path = Path(path)
    suffix = path.suffix.lower()
    check_input_file(path)
    if suffix not in READ_FORMATS:
        raise MeshFileError(f"unsupported mesh format {suffix or '(no extension)'!r}",
                            file=path, hint=f"use one of {', '.join(READ_FORMATS)}")
    if path.stat().st_size == 0:
        raise MeshFileError("file is empty", file=path, hint=REEXPORT_HINT)
    stored = None  # the coordinates' stored float type, where the format fixes it
    vertices = faces = parsed = None
    if suffix == ".iv":
        vertices, faces = read_inventor(path)
    else:
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise MeshFileError(f"cannot read file: {exc.strerror}", file=path) from None
        if suffix == ".ply":
            vertices, faces, stored, parsed = _read_ply(data, path)
        elif suffix == ".stl":
            vertices, faces, stored = _read_stl(data, path)
        if vertices is None:
            vertices, faces = _read_with_trimesh(path, suffix, data)
            if suffix == ".stl":
                from cartpipe.stlio import is_binary

                stored = np.float32 if is_binary(data) else None  # binary STL: float32
    referenced = _check_arrays(vertices, faces, path)
    if stored is not None:
        _check_rounding(vertices, faces, referenced, stored, path)
    return vertices, faces, parsed


def read_ply_fields(path):
    """A PLY file's mesh and the fields saved with it (what ``save`` writes as properties).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    vertices : (n, 3) float64 ndarray
    faces : (m, 3) int64 ndarray
    vertex_fields, face_fields : dict of str to ndarray
        One entry per property besides the coordinates and the index list; the columns
        ``name_0 .. name_{k-1}`` of a vector field as one (n, k) array (``closest_point``),
        the colour channels as ``color`` (n, 4) uint8 RGBA. A layout the numpy reader does not
        take (:mod:`cartpipe.plyio`) gives the mesh with no fields. What PLY cannot say stays
        as written: booleans come back as uint8, an (n, a, b) field as (n, a * b), and scalar
        fields named ``t_0`` and ``t_1`` (with no ``t``) as one (n, 2) field ``t``.

    Raises
    ------
    MeshFileError
        As :func:`read_mesh`.

    Examples
    --------
    >>> import tempfile
    >>> from cartpipe.values import Mesh
    >>> mesh = Mesh.from_arrays(np.eye(3), np.array([[0, 1, 2]]), label="m").with_fields(
    ...     vertex={"thickness": np.array([1.0, 2.0, 3.0]), "point": np.eye(3)}, step="example")
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     _ = write_mesh(mesh, Path(folder) / "m.ply")
    ...     _, _, fields, _ = read_ply_fields(Path(folder) / "m.ply")
    >>> fields["thickness"].tolist(), fields["point"].shape
    ([1.0, 2.0, 3.0], (3, 3))
    """
    from cartpipe.plyio import COLOR_PROPERTIES

    vertices, faces, ply = _read_mesh(path)  # the file read and parsed once, checked as read_mesh does
    if ply is None:
        return vertices, faces, {}, {}
    vertex_names = [n for n in ply.vertex.dtype.names if n not in ("x", "y", "z") and n not in COLOR_PROPERTIES]
    vertex_fields = _regrouped(ply.vertex, vertex_names)
    if all(c in ply.vertex.dtype.names for c in COLOR_PROPERTIES):
        vertex_fields["color"] = np.column_stack([ply.vertex[c] for c in COLOR_PROPERTIES]).astype(np.uint8)
    face_fields = _regrouped(ply.face, [n for n in ply.face.dtype.names if not n.startswith(ply.index_list)])
    return vertices, faces, vertex_fields, face_fields


def _regrouped(table, names) -> dict:
    """Columns of a structured array by name, ``name_0 .. name_{k-1}`` (k >= 2, in order) as one (n, k) array."""
    import re

    fields, k = {}, 0
    while k < len(names):
        match = re.fullmatch(r"(.+)_0", names[k])
        if match and match.group(1) not in names:  # a field of that name of its own: the columns stay apart
            stem, width = match.group(1), 1
            while k + width < len(names) and names[k + width] == f"{stem}_{width}":
                width += 1
            if width >= 2 and stem not in fields:
                fields[stem] = np.column_stack([table[names[k + j]] for j in range(width)])
                k += width
                continue
        fields[names[k]] = np.array(table[names[k]])
        k += 1
    return fields


def _read_ply(data: bytes, path=None):
    """(vertices, faces, stored float type, PlyData) of a PLY file in the layout :func:`cartpipe.plyio.parse_ply`
    reads, else four None."""
    from cartpipe.plyio import BrokenPly, UnusualPly, parse_ply

    try:
        ply = parse_ply(data)
    except UnusualPly:
        format_line = data[:256].split(b"\n")[1:2]
        words = format_line[0].split() if format_line else []
        if len(words) >= 2 and words[0] == b"format" and words[1] not in (
                b"ascii", b"binary_little_endian", b"binary_big_endian"):
            # trimesh reads the vertices of such a file and calls it a point cloud.
            raise MeshFileError(f"its PLY format is {words[1].decode('latin-1')!r}, not ascii, "
                                "binary_little_endian or binary_big_endian", file=path, hint=CORRUPT_HINT) from None
        return None, None, None, None
    except BrokenPly as exc:
        raise MeshFileError(f"not a readable PLY mesh: {exc} (a truncated or interrupted export?)", file=path,
                            hint=REEXPORT_HINT) from None
    kinds = [ply.vertex.dtype[name] for name in "xyz"]
    stored = min((kind for kind in kinds if kind.kind == "f"), key=lambda kind: kind.itemsize, default=None)
    return ply.vertices, ply.faces, stored, ply


def _read_stl(data: bytes, path=None):
    """(vertices, faces) of an STL file :func:`cartpipe.stlio.stl_corners` reads, joined as trimesh joins them; else (None, None)."""
    from cartpipe.stlio import is_binary, joined_corners, stl_corners

    text = _ascii_text(data, ".stl")
    corners = stl_corners(text)
    if corners is None:
        return None, None, None
    # Corners that parse as whole facets can still stop before the end: the end must be there.
    truncated = _incomplete_text(data, ".stl", None)
    if truncated:
        raise MeshFileError(f"not a complete STL mesh: {truncated} (a truncated or interrupted export?)",
                            file=path, hint=REEXPORT_HINT)
    if not np.isfinite(corners).all():
        raise MeshFileError("vertex coordinates contain NaN or Inf", file=path, hint=CORRUPT_HINT)
    _check_magnitude(corners, path)
    return (*joined_corners(corners), np.float32 if is_binary(text) else None)  # ASCII holds decimals


def _read_with_trimesh(path, suffix, data: bytes):
    import trimesh  # imported on use: it costs more than the rest of the engine together

    kind = suffix[1:].upper()
    try:
        loaded = trimesh.load(io.BytesIO(_ascii_text(data, suffix)), file_type=suffix[1:], process=False)
    except Exception:  # trimesh raises many types for malformed files; its texts mean nothing to a user
        raise MeshFileError(f"not a readable {kind} mesh: {_why_unreadable(data, suffix)}", file=path,
                            hint=REEXPORT_HINT) from None
    if isinstance(loaded, trimesh.Scene):
        meshes = [g for g in loaded.geometry.values() if isinstance(g, trimesh.Trimesh)]
        loaded = trimesh.util.concatenate(meshes) if meshes else loaded
    if isinstance(loaded, trimesh.PointCloud):
        raise MeshFileError(f"file holds {len(loaded.vertices)} points but no faces (a point cloud?)", file=path,
                            hint="cartpipe needs a triangulated surface: mesh the points first (e.g. MeshLab)")
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.vertices) == 0:
        truncated = _incomplete_text(data, suffix, 0)
        raise MeshFileError(f"not a readable {kind} mesh (no vertices found"
                            + (f"; {truncated}: a truncated or interrupted export?)" if truncated else ")"),
                            file=path, hint=REEXPORT_HINT)
    if suffix == ".stl":
        if not np.isfinite(loaded.vertices).all():
            raise MeshFileError("vertex coordinates contain NaN or Inf", file=path, hint=CORRUPT_HINT)
        _check_magnitude(np.asarray(loaded.vertices), path)
        loaded.merge_vertices(merge_tex=True, merge_norm=True, digits_vertex=None)
    truncated = _incomplete_text(data, suffix, len(loaded.faces))
    if truncated:
        raise MeshFileError(f"not a complete {kind} mesh: {truncated} (a truncated or interrupted export?)",
                            file=path, hint=REEXPORT_HINT)
    vertices = np.asarray(loaded.vertices, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        # trimesh shapes every vertex like the first vertex line: "v 1 2" gives all of them 2 coordinates.
        raise MeshFileError(f"its vertices have {vertices.shape[-1] if vertices.ndim == 2 else 'no'} coordinates, "
                            "not 3 (a vertex line with too few or too many numbers?)", file=path, hint=CORRUPT_HINT)
    return vertices, np.asarray(loaded.faces, dtype=np.int64).reshape(-1, 3)


def _incomplete_text(data: bytes, suffix: str, n_faces: int | None) -> str | None:
    """Why a text file that trimesh read is not whole, if it is not (else None).

    trimesh reads what it can and ignores the rest: a file cut off in its face list, or whose
    header declares fewer elements than it holds, gives a smaller mesh without a word. The
    counts a format states are checked against its lines: the facets of an ASCII STL (and its
    closing ``endsolid``; ``n_faces`` None checks only that end), an OFF file's vertex and face
    counts, an ASCII PLY's element counts.
    An OBJ file states no counts (and trimesh drops the vertices no face uses): one cut off at
    the end of a line is read as the smaller mesh it then is.
    """
    if suffix == ".stl":
        declared = int.from_bytes(data[80:84], "little") if len(data) >= 84 else None
        if declared is not None and len(data) == 84 + 50 * declared:
            return None  # binary
        if not data[:80].lstrip().lower().startswith(b"solid") or b"\x00" in data[:4096]:
            return (f"as a binary STL its header declares {declared} facets ({84 + 50 * declared} bytes), but the "
                    f"file has {len(data)} bytes" if declared is not None else
                    f"it has {len(data)} bytes, less than a binary STL's 84-byte header")
        # Keywords in any case, as both readers take them; counted with bytes.count (a regex over a
        # 100 MB file took as long as reading it).
        last_line = data[-4096:].lower().rstrip().rsplit(b"\n", 1)[-1].strip()
        if not last_line.startswith(b"endsolid"):
            return "its last solid has no endsolid line"
        if n_faces is not None:
            lower = data.lower()
            ends = lower.count(b"endfacet")
            starts = lower.count(b"facet") - ends
            if starts != n_faces or ends != n_faces:
                return f"{starts} facets begin and {ends} end, {n_faces} were read whole"
        return None
    lines = [line for line in data.splitlines() if line.strip() and not line.lstrip().startswith(b"#")]
    if suffix == ".off":
        header = lines[0].split() if lines else []
        rest = lines[1:]
        if header and header[0].upper().endswith(b"OFF") and len(header) == 1:
            header, rest = (rest[0].split() if rest else []), rest[1:]
        else:
            header = header[1:]
        try:
            declared_vertices, declared_faces = int(header[0]), int(header[1])
        except (IndexError, ValueError):
            return None  # trimesh read it in a layout not checked here
        if len(rest) != declared_vertices + declared_faces:
            return (f"its header declares {declared_vertices} vertices and {declared_faces} faces, "
                    f"the file holds {len(rest)} lines of them")
        return None
    if suffix == ".ply":
        end = data.find(b"end_header")
        header = data[:end].decode("ascii", "replace")
        if end < 0 or "format ascii" not in header:
            return None
        declared = sum(int(count) for count in re.findall(r"^element\s+\S+\s+(\d+)", header, re.M))
        body = [line for line in data[end:].splitlines()[1:] if line.strip()]
        if len(body) != declared:
            return f"its header declares {declared} elements, the file holds {len(body)} lines of them"
        return None
    return None


def _ascii_text(data: bytes, suffix: str) -> bytes:
    """The file with every non-ASCII byte of its text parts replaced by ``?`` (same length).

    Names and comments in latin-1 (``solid café``, a PLY ``comment``) are legal in these
    formats, but trimesh decodes text as UTF-8 and falls back on an optional charset
    detector; the mesh data itself is ASCII numbers and keywords, so nothing is lost.
    """
    if data.isascii():
        return data
    if suffix == ".ply":
        end = data.find(b"end_header")
        if end < 0 or data[:end].isascii():  # binary data after the header is not text
            return data
        return _replace_non_ascii(data[:end]) + data[end:]
    if suffix == ".stl":
        from cartpipe.stlio import is_binary

        if is_binary(data):
            return data  # binary STL: the 80-byte header is never decoded
    return _replace_non_ascii(data)


def _replace_non_ascii(data: bytes) -> bytes:
    array = np.frombuffer(data, dtype=np.uint8).copy()
    array[array >= 0x80] = ord("?")
    return array.tobytes()


def _why_unreadable(data: bytes, suffix: str) -> str:
    """A diagnosis in the user's terms of a file trimesh could not parse."""
    head = data[:4096]
    if suffix == ".ply":
        if not head.startswith(b"ply"):
            return "it does not start with a PLY header (the first line must be 'ply')"
        if b"end_header" not in data[:1 << 20]:
            return "its header has no end_header line"
        return "the data does not match the element counts in its header (a truncated or interrupted export?)"
    if suffix == ".stl":
        return ("it is neither a binary STL (84 + 50 bytes per triangle) nor an ASCII STL "
                "(solid / facet / vertex lines); a truncated export?")
    if suffix == ".off":
        return "an OFF file starts with 'OFF' and the vertex, face and edge counts"
    return "no vertex (v) and face (f) lines could be read"


def _check_magnitude(vertices, path):
    largest = float(np.abs(vertices).max()) if vertices.size else 0.0
    if largest > MAX_COORDINATE:
        raise MeshFileError(f"coordinates reach {largest:.3g}; a joint scan in mm or m stays within "
                            f"{MAX_COORDINATE:.0e}", file=path,
                            hint="the export's scale or units are broken: re-export in mm (or m with units: m)")


def _check_rounding(vertices, faces, referenced, stored, path):
    """Refuse coordinates whose stored float type rounds them by more than ROUNDING_SHARE of an edge.

    float32 keeps 24 bits: far from the origin (a scanner's or CT's frame) a step of the
    stored value can reach the size of the mesh's edges, and every area, distance and
    thickness then measures the rounding (9e6 mm from the origin: 1 mm steps, and the
    bundled layer scan's area, 0.36 mm edges, read 41.5 % too large).
    """
    largest = float(np.abs(vertices[referenced]).max())  # a stray vertex far away rounds nothing measured
    rounding = float(np.spacing(np.asarray(largest, dtype=stored)))
    sample = faces[::max(1, len(faces) // 20_000)]  # ~20k faces: their median edge is the mesh's to a few %
    lengths = np.linalg.norm(vertices[sample[:, 0]] - vertices[sample[:, 1]], axis=1)
    lengths = lengths[lengths > 0]  # edges the rounding collapsed do not hide it
    edge = float(np.median(lengths)) if len(lengths) else 0.0
    if edge > 0 and rounding > ROUNDING_SHARE * edge:
        raise MeshFileError(
            f"its {np.dtype(stored).name} coordinates, up to {largest:.4g} from the origin, are stored in steps of "
            f"{rounding:.3g}, {100 * rounding / edge:.0f} % of the median edge ({edge:.3g}): areas, distances and "
            "thicknesses would measure the file's rounding", file=path,
            hint="re-export the mesh with double-precision coordinates (PLY with double properties), or moved "
                 "near the origin (the scanner software's 'move to origin'), and transform the results back if needed")


def _check_arrays(vertices, faces, path):
    if len(vertices) == 0:
        raise MeshFileError("file holds no vertices", file=path, hint=REEXPORT_HINT)
    if len(faces) == 0:
        raise MeshFileError(f"file holds {len(vertices)} vertices but no faces (a point cloud?)", file=path,
                            hint="cartpipe needs a triangulated surface: mesh the points first (e.g. MeshLab)")
    if not np.isfinite(vertices).all():
        bad = int((~np.isfinite(vertices)).any(axis=1).sum())
        raise MeshFileError(f"{bad} vertices have NaN or Inf coordinates", file=path, hint=CORRUPT_HINT)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshFileError(f"face indices out of range (0..{len(vertices) - 1})", file=path, hint=CORRUPT_HINT)
    _check_magnitude(vertices, path)
    referenced = np.zeros(len(vertices), dtype=bool)
    referenced[faces.ravel()] = True  # a mask, not np.unique: the same vertices, in the same order, at a fraction
    used = vertices[referenced]
    if len(used) and (used == used[0]).all():
        raise MeshFileError(f"all {len(used)} vertices of the faces are at one point; the surface has no extent",
                            file=path, hint=CORRUPT_HINT)
    return referenced


_IV_BLOCK = re.compile(
    r"\b(Coordinate3|IndexedFaceSet)\s*\{[^{}]*?\b(point|coordIndex)\s*\[([^\]]*)\]", re.S)


def read_inventor(path):
    """Read an OpenInventor ASCII file: ``Coordinate3`` points and ``IndexedFaceSet`` faces.

    Each ``IndexedFaceSet`` indexes the most recent ``Coordinate3`` before it (the
    usual scanner export, one or several ``Separator`` groups). Polygons of more than
    three vertices are fan-triangulated.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    vertices : (n, 3) float64 ndarray
    faces : (m, 3) int64 ndarray

    Examples
    --------
    A file holding ``Coordinate3 { point [0 0 0, 1 0 0, 0 1 0] }
    IndexedFaceSet { coordIndex [0, 1, 2, -1] }`` gives one triangle.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="latin-1")
    except OSError as exc:
        raise MeshFileError(f"cannot read file: {exc.strerror}", file=path) from None
    if not text.lstrip().startswith("#Inventor V2"):
        raise MeshFileError("not an OpenInventor ASCII file (the first line must be '#Inventor V2.x ascii')",
                            file=path)
    text = re.sub(r"#[^\n]*", " ", text)
    all_vertices, all_faces = [], []
    offset, current = 0, None
    for node, _, body in _IV_BLOCK.findall(text):
        numbers = _parse_numbers(body.replace(",", " "), path, node)
        if node == "Coordinate3":
            if numbers.size % 3:
                raise MeshFileError("Coordinate3 point list is not a multiple of 3 numbers", file=path)
            current = numbers.reshape(-1, 3)
            offset = sum(len(v) for v in all_vertices)
            all_vertices.append(current)
        else:
            if current is None:
                raise MeshFileError("IndexedFaceSet before any Coordinate3", file=path)
            faces = _fan_triangulate(numbers.astype(np.int64), path)
            if faces.size and (faces.min() < 0 or faces.max() >= len(current)):
                raise MeshFileError(f"face indices out of range (0..{len(current) - 1})", file=path)
            all_faces.append(faces + offset)
    if not all_vertices:
        raise MeshFileError("no Coordinate3 point list found", file=path)
    vertices = np.concatenate(all_vertices)
    faces = np.concatenate(all_faces) if all_faces else np.empty((0, 3), dtype=np.int64)
    return vertices, faces


def _parse_numbers(body, path, node):
    try:
        return np.array(body.split(), dtype=np.float64)
    except ValueError:
        raise MeshFileError(f"{node} holds something that is not a number", file=path) from None


def _fan_triangulate(indices, path):
    """coordIndex with -1 separators -> triangles (a, b, c), (a, c, d), ... per polygon."""
    if indices.size == 0:
        return np.empty((0, 3), dtype=np.int64)
    if indices[-1] != -1:
        indices = np.append(indices, -1)
    ends = np.flatnonzero(indices == -1)
    starts = np.concatenate([[0], ends[:-1] + 1])
    sizes = ends - starts
    if (sizes < 3).any():
        raise MeshFileError("IndexedFaceSet holds a polygon with fewer than 3 vertices", file=path)
    triangles_per_polygon = sizes - 2
    polygon = np.repeat(np.arange(len(sizes)), triangles_per_polygon)
    corner = np.arange(triangles_per_polygon.sum()) - np.repeat(np.cumsum(triangles_per_polygon) - triangles_per_polygon,
                                                                triangles_per_polygon)
    first = indices[starts[polygon]]
    second = indices[starts[polygon] + corner + 1]
    third = indices[starts[polygon] + corner + 2]
    return np.stack([first, second, third], axis=1)


@contextlib.contextmanager
def atomic_write(path, mode="wb"):
    """Write ``path`` through a temporary file in the same folder, renamed into place on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(handle, mode) as stream:
            yield stream
        os.chmod(temporary, 0o666 & ~_umask())  # mkstemp creates 0600; results are shared files
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


COLOR_FIELD = "color"
INT32 = np.iinfo(np.int32)
UINT32 = np.iinfo(np.uint32)


def portable_field(name, values) -> np.ndarray:
    """``values`` as a type that PLY and every VTK reader know: uint8, int32, uint32, float32 or float64.

    PLY has no 64-bit integers (trimesh writes them anyway, and plyfile, MeshLab
    and VTK's vtkPLYReader then refuse or crash on the file), so indices such as
    ``closest_face`` are written as int32; booleans become uint8 (0/1).

    Parameters
    ----------
    name : str
        Field name, for the error message.
    values : ndarray
        Numeric or boolean.

    Returns
    -------
    ndarray
        The same values; an integer field outside the 32-bit range is refused.

    Examples
    --------
    >>> portable_field("closest_face", np.array([0, 7], dtype=np.int64)).dtype.name
    'int32'
    >>> portable_field("flag", np.array([True, False])).tolist()
    [1, 0]
    """
    values = np.asarray(values)
    kind = values.dtype.kind
    if kind == "b" or values.dtype == np.uint8:
        return values.astype(np.uint8)
    if kind == "f":
        return values if values.dtype in (np.float32, np.float64) else values.astype(np.float64)
    if kind in "iu":
        limits, target = (INT32, np.int32) if kind == "i" else (UINT32, np.uint32)
        if values.size and (values.min() < limits.min or values.max() > limits.max):
            raise MeshFileError(f"field {name!r} holds integers outside the 32-bit range that PLY and VTK files store",
                                hint="convert it to float64 before saving")
        return values.astype(target)
    raise MeshFileError(f"field {name!r} has type {values.dtype}, which mesh files cannot store",
                        hint="fields must be numbers or booleans")


def _columns(fields):
    """(name, 1-D portable array) per column: vector fields (n, k) become ``name_0 .. name_{k-1}``."""
    for name, values in fields.items():
        values = portable_field(name, values)
        if values.ndim == 1:
            yield name, values
        else:
            for k in range(values.reshape(len(values), -1).shape[1]):
                yield f"{name}_{k}", values.reshape(len(values), -1)[:, k]


def _colors(mesh):
    """The ``color`` field when it is (n, 4) uint8 RGBA (``render_map`` adds it), else None."""
    colors = mesh.vertex_fields.get(COLOR_FIELD)
    if colors is not None and np.asarray(colors).dtype == np.uint8 and np.shape(colors)[1:] == (4,):
        return np.asarray(colors)
    return None


def ply_file_bytes(mesh) -> bytes:
    """``mesh`` as a binary PLY file: vertex and face fields as properties, ``color`` as the vertex colours.

    Vector fields (n, k) are written as ``name_0 .. name_{k-1}``; every field gets a PLY
    type (:func:`portable_field`). A field ``color`` of (n, 4) uint8 RGBA (``render_map``
    adds it) becomes ``red, green, blue, alpha``, so any PLY viewer shows the map. The layout
    is :func:`cartpipe.plyio.ply_bytes`'s.
    """
    from cartpipe.plyio import ply_bytes

    colors = _colors(mesh)
    vertex_fields = {k: v for k, v in mesh.vertex_fields.items() if not (k == COLOR_FIELD and colors is not None)}
    try:
        return ply_bytes(mesh.vertices, mesh.faces, list(_columns(vertex_fields)), list(_columns(mesh.face_fields)),
                         colors)
    except ValueError as exc:
        raise MeshFileError(f"cannot write the fields as PLY properties: {exc}",
                            hint="rename the fields (one word each, not x, y, z or a colour channel)") from None


def mesh_to_trimesh(mesh):
    """A trimesh copy of ``mesh`` whose vertex and face fields become PLY properties.

    Vector fields (n, k) are written as ``name_0 .. name_{k-1}``; every field gets a
    PLY type (:func:`portable_field`). A field ``color`` of (n, 4) uint8 RGBA
    (``render_map`` adds it) becomes the vertex colours, so any PLY viewer shows the map.
    """
    import trimesh

    tm = trimesh.Trimesh(vertices=mesh.vertices, faces=mesh.faces, process=False, validate=False)
    colors = _colors(mesh)
    vertex_fields = {k: v for k, v in mesh.vertex_fields.items() if not (k == COLOR_FIELD and colors is not None)}
    for name, values in _columns(vertex_fields):
        tm.vertex_attributes[name] = values
    for name, values in _columns(mesh.face_fields):
        tm.face_attributes[name] = values
    if colors is not None:
        tm.visual = trimesh.visual.ColorVisuals(tm, vertex_colors=colors)
    return tm


VTK_TYPES = {"uint8": "UInt8", "int32": "Int32", "uint32": "UInt32", "float32": "Float32", "float64": "Float64",
             "int64": "Int64"}


def _vtk_data_array(values, name=None, indent=8) -> str:
    """One ``<DataArray format="binary">``: base64 of a UInt64 byte count followed by the little-endian values.

    VTK encodes the count and the data of an uncompressed array as one base64 stream.
    """
    from xml.sax.saxutils import quoteattr  # imported on use: it pulls in urllib and http (25 ms)

    values = np.ascontiguousarray(values)
    values = values.astype(values.dtype.newbyteorder("<"), copy=False)
    components = 1 if values.ndim == 1 else values.shape[1]
    raw = values.tobytes()
    encoded = base64.b64encode(np.uint64(len(raw)).astype("<u8").tobytes() + raw).decode("ascii")
    named = f" Name={quoteattr(name)}" if name is not None else ""
    return (f'{" " * indent}<DataArray type="{VTK_TYPES[values.dtype.name]}"{named} '
            f'NumberOfComponents="{components}" format="binary">\n{" " * indent}  {encoded}\n'
            f'{" " * indent}</DataArray>\n')


def vtp_bytes(mesh) -> bytes:
    """``mesh`` as a VTK XML PolyData file: every vertex field as point data, every face field as cell data.

    Vector fields keep their components (``closest_point`` is one 3-component array);
    ``color`` (RGBA uint8) is a 4-component UInt8 array that ParaView can show directly.
    Points are float64, so nothing is lost.
    """
    n_faces = mesh.n_faces
    parts = ['<?xml version="1.0"?>\n',
             '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64">\n',
             "  <PolyData>\n",
             f'    <Piece NumberOfPoints="{mesh.n_vertices}" NumberOfVerts="0" NumberOfLines="0" '
             f'NumberOfStrips="0" NumberOfPolys="{n_faces}">\n']
    for tag, fields in (("PointData", mesh.vertex_fields), ("CellData", mesh.face_fields)):
        parts.append(f"      <{tag}>\n")
        for name, values in fields.items():
            values = portable_field(name, values)
            parts.append(_vtk_data_array(values.reshape(len(values), -1) if values.ndim > 1 else values, name))
        parts.append(f"      </{tag}>\n")
    parts += ["      <Points>\n", _vtk_data_array(np.asarray(mesh.vertices, dtype=np.float64)), "      </Points>\n",
              "      <Polys>\n",
              _vtk_data_array(np.asarray(mesh.faces, dtype=np.int64).ravel(), "connectivity"),
              _vtk_data_array(np.arange(1, n_faces + 1, dtype=np.int64) * 3, "offsets"),
              "      </Polys>\n", "    </Piece>\n", "  </PolyData>\n", "</VTKFile>\n"]
    return "".join(parts).encode("ascii")


def write_mesh(mesh, path):
    """Write ``mesh`` atomically; PLY and VTP files carry its vertex and face fields.

    Parameters
    ----------
    mesh : cartpipe.Mesh
    path : str or Path
        ``.ply`` (binary; fields as properties, ``color`` as the vertex colours),
        ``.vtp`` (VTK XML PolyData; fields as point and cell data), ``.stl``, ``.obj``
        or ``.off`` (geometry only).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in WRITE_FORMATS:
        raise MeshFileError(f"cannot write {suffix or 'files without an extension'}", file=path,
                            hint=f"use one of {', '.join(WRITE_FORMATS)}")
    if suffix == ".vtp":
        data = vtp_bytes(mesh)
    elif suffix == ".ply":
        data = ply_file_bytes(mesh)
    else:
        data = mesh_to_trimesh(mesh).export(file_type=suffix[1:])
    with atomic_write(path, "wb") as stream:
        stream.write(data if isinstance(data, bytes) else data.encode("utf-8"))
