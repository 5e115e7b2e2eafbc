"""What several kernels share that is not geometry: refusals, field lookups and target files.

No kernel imports another kernel (issue #17), so what two kernels share lives in
:mod:`cartpipe.geometry` when it is numbers and here when it is engine-level: a check
that refuses an input with a :class:`~cartpipe.errors.KernelError` naming the fix
(:func:`refuse_unmerged_export`, :func:`vertex_scalar_field`), a part named in a message (:func:`describe_part`), a field name two kernels
must agree on (:data:`PIECE_FIELD`, :data:`MIN_PART_FRACTION`), and the alignment-target CSV files of
``align_targets`` and ``cartpipe precision`` (:func:`read_targets`, :func:`match_targets`).
It imports the engine and the geometry library, never a kernel.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from cartpipe import KernelError
from cartpipe.geometry.components import components_joined_by_coincident_vertices


def refuse_unmerged_export(mesh, pieces: str, consequence: str, step: str):
    """Exit 2 when a mesh's pieces touch through duplicate vertices (an unmerged export), naming the fix."""
    coincident = components_joined_by_coincident_vertices(mesh.vertices, mesh.faces)
    if coincident:
        raise KernelError(
            f"mesh {mesh.label!r} falls apart into {pieces} that touch through {coincident} duplicate vertices "
            f"(an unmerged export: faces do not share their corners); {consequence}",
            hint=f"add a `repair` step before {step} (it merges duplicate vertices)")


def describe_part(mesh, labels, part) -> str:
    """``"cartilage part 2 of 3 (1234 mm^2, centred at (x, y, z) mm)"``: part ``part`` of ``labels`` (per face), for messages."""
    inside = labels == part
    area = float(mesh.face_areas[inside].sum())
    centre = mesh.vertices[np.unique(mesh.faces[inside])].mean(axis=0)
    return (f"{mesh.label} part {part + 1} of {int(labels.max()) + 1} ({area:.4g} mm^2, centred at "
            f"({centre[0]:.1f}, {centre[1]:.1f}, {centre[2]:.1f}) mm)")


#: A normal radius above this share of a surface part's size (its bounding-box diagonal) averages the
#: normals and ray ends over the part's shape, not the surface around each vertex. On the Lenhart
#: patella (cartilage 55.6 mm across, limit 3.5 mm) the median thickness moves by -1.5 % at 3 mm,
#: -3.3 % at 5 mm and -6.3 % at 10 mm against the default 1 mm.
NORMAL_RADIUS_SHARE = 1 / 16


def normal_radius_warning(radius_mm: float, *meshes) -> str | None:
    """A warning when ``radius_mm`` exceeds :data:`NORMAL_RADIUS_SHARE` of the smallest of ``meshes``.

    The size is the bounding-box diagonal of each mesh's smallest substantial part (at least
    :data:`MIN_PART_FRACTION` of its largest part by area) where its components are known already
    (``drop_debris`` found them), else of the whole mesh: the check adds no sort of its own.
    """
    if radius_mm <= 0:
        return None
    smallest = None
    for mesh in meshes:
        for size in _part_sizes(mesh):
            if smallest is None or size < smallest[0]:
                smallest = (size, mesh.label)
    if smallest is None or radius_mm <= NORMAL_RADIUS_SHARE * smallest[0]:
        return None
    size, label = smallest
    return (f"normal_radius_mm = {radius_mm:g} mm is {100 * radius_mm / size:.0f} % of the size of {label!r} "
            f"({size:.3g} mm across): the normals and ray ends follow the shape of the whole part there, not the "
            f"surface around each vertex, which biases the values (lower it to at most {NORMAL_RADIUS_SHARE * size:.2g} "
            "mm; the default 1 mm suits human joints, a small animal's needs less)")


def warn_normal_radius(ctx, radius_mm: float, *meshes):
    """Warn in the step report when :func:`normal_radius_warning` has something to say."""
    warning = normal_radius_warning(radius_mm, *meshes)
    if warning:
        ctx.warn(warning)


def _part_sizes(mesh):
    """Bounding-box diagonals of the mesh's substantial parts (or of the whole mesh, components unknown)."""
    if not mesh.n_faces:
        return []
    if "face_labels" not in mesh._facts:
        return [float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))]
    labels, areas = mesh.face_labels, mesh.face_areas
    part_area = np.bincount(labels, weights=areas)
    corners = mesh.vertices[mesh.faces[:, 0]]
    sizes = []
    for part in np.flatnonzero(part_area >= MIN_PART_FRACTION * part_area.max()):
        inside = corners[labels == part]
        sizes.append(float(np.linalg.norm(inside.max(axis=0) - inside.min(axis=0))))
    return sizes


# Face field of the pieces drop_debris keeps (0, 1, ... by area), read by pair_parts.
PIECE_FIELD = "piece"
# A tibial plateau is about half the tibial cartilage; scanner debris and the synthetic
# fragments (0.6-2 mm across) hold well under 2 % of a joint surface's area: parts smaller than
# this share of the largest are debris (drop_debris drops them, largest_component warns of larger ones).
MIN_PART_FRACTION = 0.05


def vertex_scalar_field(mesh, field: str, kernel_name: str) -> np.ndarray:
    """The per-vertex field ``field`` of ``mesh`` as float64 values, or a KernelError saying why not."""
    if field not in mesh.vertex_fields:
        raise KernelError(f"mesh {mesh.label!r} has no vertex field {field!r}",
                          hint=f"its vertex fields: {', '.join(mesh.vertex_fields) or 'none'}")
    values = np.asarray(mesh.vertex_fields[field], dtype=np.float64)
    if values.ndim != 1:
        raise KernelError(f"vertex field {field!r} has shape {values.shape}; {kernel_name} needs one value per vertex")
    return values


#: Target coordinates this large are no measurement (in any unit a CSV holds): refused.
MAX_TARGET_COORDINATE = 1e12


def read_targets(path) -> tuple:
    """Read target coordinates from a CSV file.

    Rows are ``x, y, z`` or ``name, x, y, z``; a first row that is not numeric is a
    header and skipped. Blank lines and lines starting with ``#`` are ignored.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    names : list of str or None
        Target names when the file has a name column, else None.
    points : (k, 3) float ndarray

    Raises
    ------
    KernelError
        Missing file, or a row that is not 3 finite numbers (optionally after a name).
    """
    path = Path(path)
    if not path.is_file():
        raise KernelError(f"target file {path} not found", hint="check moving_csv / fixed_csv")
    names, points = [], []
    with open(path, newline="") as handle:
        rows = [row for row in csv.reader(handle) if row and any(c.strip() for c in row)
                and not row[0].lstrip().startswith("#")]
    for number, row in enumerate(rows, start=1):
        cells = [c.strip() for c in row if c.strip() != ""]
        named = len(cells) == 4
        try:
            xyz = [float(c) for c in cells[-3:]] if len(cells) in (3, 4) else None
        except ValueError:
            xyz = None
        if xyz is None:
            if number == 1:
                continue
            raise KernelError(f"{path}: row {number} is {','.join(row)!r}, not 'x,y,z' or 'name,x,y,z'")
        if not all(np.isfinite(xyz)) or max(abs(c) for c in xyz) >= MAX_TARGET_COORDINATE:
            # float() reads 'nan', 'inf' and 1e308: a study would report NaN (invalid JSON) or overflow.
            raise KernelError(f"{path}: row {number} is {','.join(row)!r}: a coordinate that is not a finite "
                              f"number below {MAX_TARGET_COORDINATE:g}",
                              hint="export the targets as measured; a target that was not digitised is left out "
                                   "of the file, not written as NaN")
        names.append(cells[0] if named else None)
        points.append(xyz)
    if not points:
        raise KernelError(f"{path}: no target coordinates found", hint="one target per row: name,x,y,z or x,y,z")
    has_names = all(n is not None for n in names)
    return (names if has_names else None), np.array(points, dtype=np.float64).reshape(-1, 3)


def match_targets(moving_names, moving, fixed_names, fixed):
    """Pair the targets of two files: by name when both have names, else by row order.

    Returns
    -------
    moving, fixed : (k, 3) float ndarray
        Corresponding rows.
    names : list of str
        Names of the paired targets (row numbers when unnamed).
    unmatched : list of str
        Names found in only one of the files (left out of the fit).
    """
    if moving_names is None or fixed_names is None:
        if len(moving) != len(fixed):
            raise KernelError(f"the target files list {len(moving)} and {len(fixed)} targets",
                              hint="list the same targets in the same order, or add a name column to both")
        return moving, fixed, [str(i + 1) for i in range(len(moving))], []
    for names, which in ((moving_names, "moving"), (fixed_names, "fixed")):
        if len(set(names)) != len(names):
            raise KernelError(f"the {which} target file names a target twice")
    common = [name for name in moving_names if name in set(fixed_names)]
    unmatched = sorted(set(moving_names).symmetric_difference(fixed_names))
    moving_index = {n: i for i, n in enumerate(moving_names)}
    fixed_index = {n: i for i, n in enumerate(fixed_names)}
    return (moving[[moving_index[n] for n in common]], fixed[[fixed_index[n] for n in common]], common,
            unmatched)


