"""``load`` and ``save``: mesh files in and out of the stack, in millimetres.

Method: docs/methods/units.md; how the units are judged is :mod:`cartpipe.geometry.units`.
"""

from __future__ import annotations

from pathlib import Path

from cartpipe import Input, KernelError, Output, Param, kernel
from cartpipe.geometry.units import (MAX_EXTENT_MM, METRE_SUSPICION_EXTENT, MIN_EXTENT_MM, MIN_SURFACE_FACES,
                                     SCALE_TO_MM, measured_extent, span)
from cartpipe.meshio import WRITE_FORMATS, read_mesh, write_mesh
from cartpipe.values import Mesh



UNIT_NAMES = {"mm": "millimetres", "cm": "centimetres", "in": "inches", "m": "metres"}


def _ratio(units) -> str:
    """How far apart the lengths of the first and last of ``units`` are, e.g. '2.54 times'."""
    return f"{SCALE_TO_MM[units[-1]] / SCALE_TO_MM[units[0]]:.3g} times"


@kernel(
    "load",
    pushes=[Output("mesh", description="the mesh, in mm")],
    params=[
        Param("path", "path", description="mesh file (.ply, .stl, .obj, .off, .iv); usually ${input_name}"),
        Param("units", str, "mm", description="units of the file; cm, in and m are scaled to mm",
              choices=tuple(SCALE_TO_MM)),
        Param("label", str, "", description="label of the mesh (default: the input name, else the file name)"),
        Param("min_extent_mm", float, MIN_EXTENT_MM, unit="mm", min=0.0,
              description="the measured surface (largest piece) must span at least this; smaller means the "
                          "units are wrong (human joints span 20-100 mm; lower it for small specimens)"),
        Param("max_extent_mm", float, MAX_EXTENT_MM, unit="mm", min=0.0, exclusive_min=True,
              description="and at most this; larger means the units are wrong (the shipped pipelines set "
                          "300 on their cartilage loads: a joint's cartilage spans 20-150 mm)"),
    ],
)
def load(ctx, *, path, units, label, min_extent_mm=MIN_EXTENT_MM, max_extent_mm=MAX_EXTENT_MM):
    """Read a mesh file and push it, scaled to millimetres.

    Refused (exit 2) when the size of the surface that will be measured does not fit the
    declared ``units`` (e.g. a knee in metres read as mm), or with fewer than 4 triangles.
    Method: docs/methods/units.md.
    """
    vertices, faces = read_mesh(path)
    if len(faces) < MIN_SURFACE_FACES:
        raise KernelError(f"{path}: the mesh has only {len(faces)} triangle{'s' if len(faces) > 1 else ''}; "
                          f"a scanned surface has at least {MIN_SURFACE_FACES}",
                          hint="check that the file is the full export, not a fragment or a placeholder")
    # The mesh is made first so that the components found here stay with it for the next steps;
    # the arrays are new, so the Mesh may keep them rather than copy them.
    vertices.flags.writeable = faces.flags.writeable = False
    read = Mesh(vertices, faces)
    if not read.area > 0:
        # Else the extent of nothing reads as a file in smaller units.
        raise KernelError(f"{path}: all {len(faces)} triangles of the mesh are degenerate (no area)",
                          hint="the file is corrupt: re-export it from the scanner or segmentation software")
    extent = measured_extent(read.vertices, read.faces, read.face_labels, read.face_areas)
    extent_mm = extent * SCALE_TO_MM[units]

    def pieces():
        return "" if extent == span(vertices, faces) else \
            " (its largest pieces; stray vertices and small pieces are not counted)"

    if units == "mm" and extent < METRE_SUSPICION_EXTENT:
        raise KernelError(
            f"{path}: the surface spans only {extent:.4g} units{pieces()}; it looks like it is in metres",
            hint="set `units: m` on this load step (or --set units=m if the pipeline has a units param)",
        )
    if extent_mm < min_extent_mm:
        # The units that would give the surface a joint's size, the largest first (cm before m).
        fitting = [unit for unit, scale in SCALE_TO_MM.items()
                   if scale > SCALE_TO_MM[units] and min_extent_mm <= extent * scale <= MAX_EXTENT_MM]
        raise KernelError(
            f"{path}: with units: {units} the surface spans only {extent_mm:.4g} mm{pieces()}, less than a "
            f"joint surface (min_extent_mm = {min_extent_mm:g}); it looks like it is in "
            + (" or ".join(UNIT_NAMES[unit] for unit in fitting) if fitting else "smaller units than declared"),
            hint=(f"set the units the file is in ({' or '.join(f'--set units={unit}' for unit in fitting)}, or "
                  f"units: on the load step{'; they give sizes ' + _ratio(fitting) + ' apart' if len(fitting) > 1 else ''}); "
                  if fitting else "") + "for a specimen this small, lower min_extent_mm on the load step")
    if extent_mm > max_extent_mm:
        what = "joint surface" if max_extent_mm >= MAX_EXTENT_MM else "cartilage surface"
        raise KernelError(f"{path}: with units: {units} the surface would span {extent_mm:.4g} mm{pieces()}, "
                          f"more than a {what} does (max_extent_mm = {max_extent_mm:g}); "
                          + ("it is probably in mm already" if units != "mm" else
                             "check the file's units and scale (a file converted from inches twice is 25.4 "
                             "times too large)"),
                          hint=("use --set units=mm (or `units: mm` on the load step)" if units != "mm" else
                                "scale the file to mm") + "; for a specimen this large, raise max_extent_mm on the "
                                                          "load step")
    name = label or Path(path).stem
    ctx.note(path=str(path), vertices=len(vertices), faces=len(faces), units=units,
             scaled_by=SCALE_TO_MM[units], extent_mm=round(extent_mm, 6))
    step = f"load {path} ({units}" + (", scaled to mm)" if units != "mm" else ")")
    # In mm the positions stay, and with them every fact found so far (face areas too).
    scaled = read.vertices * SCALE_TO_MM[units] if units != "mm" else None
    return read.replace(vertices=scaled, label=name, step=step)


@kernel(
    "save",
    pops=[Input("mesh", keep=True, description="mesh to write (left on the stack)")],
    params=[
        Param("path", "path", description="output file, relative to --out; the suffix picks the format: "
                                          ".ply or .vtp keep every field, .stl/.obj/.off only the geometry",
              writes=True, suffixes=WRITE_FORMATS),
    ],
)
def save(ctx, mesh, *, path):
    """Write the top mesh to a file under the run's ``--out`` folder.

    The suffix of ``path`` picks the format. ``.ply`` (binary) carries every vertex
    and face field (``distance``, ``thickness``...) as a property of a PLY type
    (int32, float64, uint8...) and ``color`` as the vertex colours, for MeshLab and
    plyfile; VTK's own PLY reader shows only the geometry and the colours. ``.vtp``
    (VTK XML PolyData) carries every field as point or cell data, for ParaView,
    3D Slicer and pymskt. ``.stl``, ``.obj`` and ``.off`` hold only the geometry. Files are
    staged and moved into ``--out`` only when the whole pipeline succeeds, so a failed run
    leaves nothing half-written. Without
    ``--out`` the step is skipped (and says so).
    """
    target = ctx.output_file(path)
    if target is None:
        ctx.log(f"no --out folder: not saving {path}")
        ctx.note(saved=None)
        return
    write_mesh(mesh, target)
    ctx.note(saved=path)
