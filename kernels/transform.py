"""``transform``: move a mesh by a 4x4 matrix read from a file (Grabner et al. 2007, Section 3.8).

Method: docs/methods/transform-align.md; the motions are :mod:`cartpipe.geometry.rigid_motion`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.meshio import MAX_COORDINATE
from cartpipe.geometry.rigid_motion import (RIGID_TOLERANCE, apply_transform, nearest_rotation, rigidity_error,
                                            rotation_angle_deg)
from cartpipe.geometry.areas import triangle_areas
from cartpipe.geometry.units import SCALE_TO_MM

#: A matrix this far from rigid (|R^T R - I| or |det R - 1|) is a rigid motion written with too few digits
#: or fitted to markers (a rotation printed with 5 decimals: 1e-5; a motion-capture fit: 1e-4): its R is
#: replaced by the nearest rotation. Farther, it is refused unless allow_scale.
NEAR_RIGID_TOLERANCE = 1e-3
#: ... as long as replacing it moves no vertex by more than this (mm): beyond, the matrix's digits do not
#: fix the pose to the contact's eps1 and it is refused.
ORTHONORMALISED_MAX_MM = 1e-3


def read_matrix(path) -> np.ndarray:
    """Read a 4x4 homogeneous matrix from a text file.

    Four rows of four numbers separated by spaces, tabs, commas or semicolons (numpy's
    printed brackets are read as spaces, a byte-order mark is skipped); blank lines and
    lines starting with ``#`` are ignored.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    (4, 4) float ndarray

    Raises
    ------
    KernelError
        Missing or unreadable file, not 4x4, non-finite entries, or a bottom row that
        is not ``0 0 0 1`` (with a hint when the matrix looks transposed).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> pose = Path(tempfile.mkdtemp()) / "pose.txt"
    >>> _ = pose.write_text("1 0 0 5\\n0 1 0 0\\n0 0 1 0\\n0 0 0 1")
    >>> read_matrix(pose)
    array([[1., 0., 0., 5.],
           [0., 1., 0., 0.],
           [0., 0., 1., 0.],
           [0., 0., 0., 1.]])
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise KernelError(f"cannot read the matrix file {path}: {exc}",
                          hint="give a text file with 4 rows of 4 numbers") from None
    rows = []
    for line in text.lstrip("\ufeff").splitlines():  # a byte-order mark from a Windows editor
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        # Commas, semicolons and numpy's brackets (a printed array) separate numbers like spaces.
        fields = line.replace(",", " ").replace(";", " ").replace("[", " ").replace("]", " ").split()
        if not fields:
            continue
        try:
            rows.append([float(x) for x in fields])
        except ValueError:
            raise KernelError(f"{path}: not a row of numbers: {line!r}",
                              hint="4 rows of 4 numbers separated by spaces or commas") from None
    if len(rows) != 4 or any(len(row) != 4 for row in rows):
        shape = f"{len(rows)} rows of {sorted({len(r) for r in rows})} numbers" if rows else "no numbers"
        raise KernelError(f"{path}: a 4x4 matrix is needed, found {shape}",
                          hint="write the homogeneous matrix [R t; 0 0 0 1] as 4 rows of 4 numbers")
    matrix = np.array(rows)
    if not np.isfinite(matrix).all():
        raise KernelError(f"{path}: the matrix holds NaN or infinite entries")
    if not np.allclose(matrix[3], [0, 0, 0, 1], rtol=0, atol=RIGID_TOLERANCE):
        transposed = np.allclose(matrix[:, 3], [0, 0, 0, 1], rtol=0, atol=RIGID_TOLERANCE)
        raise KernelError(f"{path}: the bottom row is {matrix[3].tolist()}, not [0, 0, 0, 1]",
                          hint="the matrix looks transposed (row-vector convention): transpose it"
                          if transposed else "write the homogeneous matrix [R t; 0 0 0 1]")
    return matrix


@kernel(
    "transform",
    pops=[Input("mesh", description="mesh to move")],
    pushes=[Output("mesh", like="mesh", description="the mesh in the target frame (same label and fields)")],
    params=[
        Param("matrix", str, "", description="file with the 4x4 matrix [R t; 0 0 0 1] (t in mm); "
              "empty: identity"),
        Param("allow_scale", bool, False, description="accept a non-rigid matrix (scale, shear, mirror)"),
        Param("units", str, "", choices=("",) + tuple(SCALE_TO_MM),
              description="units of the matrix's translation column (cm, in and m are scaled to mm); empty: mm, "
                          "warned about when the meshes were read in other units"),
        Param("mesh_units", str, "mm", choices=tuple(SCALE_TO_MM),
              description="units the meshes were read in (load's units): a translation in other units is warned about"),
    ],
)
def transform(ctx, mesh, *, matrix, allow_scale, units="", mesh_units="mm"):
    """Move a mesh rigidly by a 4x4 homogeneous matrix read from a text file.

    ``matrix`` names a file of 4 rows of 4 numbers, ``[R t; 0 0 0 1]`` with ``t`` in mm; an
    empty ``matrix`` leaves the mesh where it is. A matrix that is not rigid is refused
    unless ``allow_scale: true``. Method: docs/methods/transform-align.md#transform.
    """
    if not matrix:
        ctx.note(matrix="identity")
        return mesh
    homogeneous = read_matrix(matrix)
    said = bool(units)
    units = units or "mm"
    homogeneous[:3, 3] *= SCALE_TO_MM[units]
    linear = homogeneous[:3, :3]
    error = rigidity_error(linear)
    determinant = float(np.linalg.det(linear))
    if not said and units != mesh_units and np.any(homogeneous[:3, 3]):
        ctx.warn(f"{matrix}: the translation is read in mm and the meshes were in {mesh_units}: if the matrix "
                 f"came with the meshes, in {mesh_units}, say so (contact.yaml: --set transform_units={mesh_units}; "
                 f"--set transform_units=mm confirms mm); read in mm, it moves {mesh.label!r} by "
                 f"{np.linalg.norm(homogeneous[:3, 3]):.4g} mm")
    orthonormalised = False
    # How far the matrix's inexactness may move the mesh: the error times its farthest vertex from the
    # origin (CT data sits ~850 mm from it, where 1e-4 is 0.08 mm, eight times the contact's eps1).
    reach = float(np.abs(mesh.vertices).max()) * np.sqrt(3) if mesh.n_vertices else 0.0
    rotation = nearest_rotation(linear) if determinant > 0 else None
    moved_by = float(np.abs(rotation - linear).max()) * reach if rotation is not None else np.inf
    if (RIGID_TOLERANCE < error <= NEAR_RIGID_TOLERANCE and moved_by <= ORTHONORMALISED_MAX_MM
            and not allow_scale):
        # A rigid motion written with a digit too few: the nearest rotation moves the mesh rigidly.
        homogeneous[:3, :3] = rotation
        linear, orthonormalised = homogeneous[:3, :3], True
        ctx.note(orthonormalised_from_error=error, orthonormalised_moves_mm=moved_by)
        error = rigidity_error(linear)
    if error > RIGID_TOLERANCE:
        if not allow_scale:
            near = error <= NEAR_RIGID_TOLERANCE and determinant > 0
            raise KernelError(
                f"{matrix}: the matrix is not rigid (|R^T R - I| or |det R - 1| is {error:.3g}, "
                f"det R = {determinant:.6g}; tolerance {RIGID_TOLERANCE:g})"
                + (f": at this mesh's distance from the origin that uncertainty moves it by up to {moved_by:.2g} mm"
                   if near else ""),
                hint=("write R with more digits (at least 7 significant ones), or the pose relative to a point "
                      "near the joint" if near else
                      "a loaded pose is a rigid motion; fix the matrix, or set allow_scale: true on the transform "
                      "step if scaling is intended (contact.yaml's transforms take rigid matrices only)"))
        if abs(determinant) < 1e-12:
            raise KernelError(f"{matrix}: the matrix is singular (det R = {determinant:.3g})")
    vertices, faces = apply_transform(mesh.vertices, mesh.faces, homogeneous)
    if error > RIGID_TOLERANCE:
        # The mesh's own area ratio: |det|^(2/3) is that of a uniform scale only (a shear keeps det 1).
        before = float(triangle_areas(mesh.vertices, mesh.faces).sum())
        ratio = float(triangle_areas(vertices, faces).sum()) / before if before > 0 else float("nan")
        ctx.warn(f"non-rigid transform: the area scales by {ratio:.6g} and the volume by {abs(determinant):.6g}"
                 + (" and the mesh is mirrored (winding reversed)" if determinant < 0 else ""))
    largest = float(np.abs(vertices).max()) if len(vertices) else 0.0
    if not largest <= MAX_COORDINATE:  # NaN too
        # The bound every loaded file meets: beyond it float32 searches (and the joint) lose all meaning.
        raise KernelError(f"{matrix}: the moved {mesh.label!r} reaches coordinates of {largest:.3g} mm; a joint "
                          f"stays within {MAX_COORDINATE:.0e} mm",
                          hint="check the matrix's translation column (mm) and that it is the pose of this mesh")
    ctx.note(matrix=str(matrix), rigidity_error=error, determinant=determinant, orthonormalised=orthonormalised,
             translation_units=units,
             rotation_deg=rotation_angle_deg(linear) if error <= RIGID_TOLERANCE else None,
             translation_mm=homogeneous[:3, 3].tolist())
    return mesh.replace(vertices=vertices, faces=faces, step=f"transform ({Path(matrix).name})")
