"""``load`` and ``save``: mesh files in and out of the stack, in millimetres."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.meshio import read_mesh, write_mesh
from cartpipe.values import Mesh

SCALE_TO_MM = {"mm": 1.0, "m": 1000.0}
# A joint surface in mm spans tens of mm; the same surface in metres spans hundredths.
METRE_SUSPICION_EXTENT = 1.0
# A tetrahedron is the smallest closed surface; fewer faces cannot be a scan of a joint.
MIN_SURFACE_FACES = 4


@kernel(
    "load",
    pushes=[Output("mesh", description="the mesh, in mm")],
    params=[
        Param("path", "path", description="mesh file (.ply, .stl, .obj, .off, .iv); usually ${input_name}"),
        Param("units", str, "mm", description="units of the file; m is scaled to mm", choices=("mm", "m")),
        Param("label", str, "", description="label of the mesh (default: the input name, else the file name)"),
    ],
)
def load(ctx, *, path, units, label):
    """Read a mesh file and push it, scaled to millimetres.

    A file whose bounding box is smaller than 1 unit in every direction is taken
    to be in metres and refused unless ``units: m`` is given: a knee in metres read
    as mm would give areas a million times too small, silently. A file with fewer
    than 4 triangles is refused: it cannot be a scanned surface.
    """
    vertices, faces = read_mesh(path)
    if len(faces) < MIN_SURFACE_FACES:
        raise KernelError(f"{path}: the mesh has only {len(faces)} triangle{'s' if len(faces) > 1 else ''}; "
                          f"a scanned surface has at least {MIN_SURFACE_FACES}",
                          hint="check that the file is the full export, not a fragment or a placeholder")
    extent = float(np.ptp(vertices, axis=0).max())
    if units == "mm" and extent < METRE_SUSPICION_EXTENT:
        raise KernelError(
            f"{path}: the mesh spans only {extent:.4g} units; it looks like it is in metres",
            hint="set `units: m` on this load step (or --set units=m if the pipeline has a units param)",
        )
    if units == "m" and extent * SCALE_TO_MM["m"] > 2000:
        raise KernelError(f"{path}: with units: m the mesh would span {extent:.4g} m; it is probably in mm already",
                          hint="use `units: mm`")
    vertices = vertices * SCALE_TO_MM[units]
    name = label or Path(path).stem
    ctx.note(path=str(path), vertices=len(vertices), faces=len(faces), units=units,
             scaled_by=SCALE_TO_MM[units], extent_mm=round(extent * SCALE_TO_MM[units], 6))
    step = f"load {path} ({units}" + (", scaled to mm)" if units != "mm" else ")")
    return Mesh.from_arrays(vertices, faces, label=name, history=(step,))


@kernel(
    "save",
    pops=[Input("mesh", keep=True, description="mesh to write (left on the stack)")],
    params=[
        Param("path", "path", description="output file, relative to --out; the suffix picks the format: "
                                          ".ply or .vtp keep every field, .stl/.obj/.off only the geometry",
              writes=True),
    ],
)
def save(ctx, mesh, *, path):
    """Write the top mesh to a file under the run's ``--out`` folder.

    The suffix of ``path`` picks the format. ``.ply`` (binary) carries every vertex
    and face field (``distance``, ``thickness``...) as a property of a PLY type
    (int32, float64, uint8...) and ``color`` as the vertex colours, for MeshLab and
    plyfile; VTK's own PLY reader shows only the geometry and the colours. ``.vtp``
    (VTK XML PolyData) carries every field as point or cell data, for ParaView,
    3D Slicer and pymskt. ``.stl``, ``.obj`` and ``.off`` hold only the geometry. Files are staged and moved into ``--out`` only when the whole
    pipeline succeeds, so a failed run leaves nothing half-written. Without
    ``--out`` the step is skipped (and says so).
    """
    target = ctx.output_file(path)
    if target is None:
        ctx.log(f"no --out folder: not saving {path}")
        ctx.note(saved=None)
        return
    write_mesh(mesh, target)
    ctx.note(saved=path)
