"""The thickness pipeline's saved meshes, written by the installed wheel, opened by the readers users have.

Called by .ci/run with the test venv's python (which has plyfile and VTK) on the folder that
.ci/check_wheel.py had the wheel's ``cartpipe run thickness demo`` write. Checks that the PLY
opens in plyfile with its ``thickness`` field and in VTK's vtkPLYReader (geometry and the
thickness colour map: vtkPLYReader reads no other vertex property), and that the VTP carries
the same thickness field for ParaView and 3D Slicer. Exits non-zero on the first failed check.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import plyfile
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkIOPLY import vtkPLYReader
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader


def check(condition, message):
    if not condition:
        sys.exit(f"check_saved_meshes: FAILED: {message}")
    print(f"check_saved_meshes: ok: {message}")


def read_with_vtk(reader_class, path):
    reader = reader_class()
    reader.SetFileName(str(path))
    reader.Update()
    return reader.GetOutput()


saved = Path(sys.argv[1])
results = json.loads((saved / "results.json").read_text())["results"]
vertex = plyfile.PlyData.read(str(saved / "bone_thickness.ply"))["vertex"].data
thickness = np.asarray(vertex["thickness"], dtype=np.float64)
mean = results["thickness_mean"]["value"]
check(abs(np.nanmean(thickness) - mean) <= 1e-12 * mean,
      f"plyfile reads the thickness field (mean {np.nanmean(thickness):.4f} mm, as the results say)")
from_ply = read_with_vtk(vtkPLYReader, saved / "bone_thickness.ply")
colours = from_ply.GetPointData().GetArray("RGBA")
check(from_ply.GetNumberOfPoints() == len(thickness) and colours is not None,
      f"vtkPLYReader opens the PLY: {from_ply.GetNumberOfPoints()} points with the thickness colour map")
from_vtp = read_with_vtk(vtkXMLPolyDataReader, saved / "bone_thickness.vtp")
check(np.array_equal(vtk_to_numpy(from_vtp.GetPointData().GetArray("thickness")), thickness, equal_nan=True),
      "the VTP carries the same thickness field for ParaView and 3D Slicer")
