"""The Python API: ``cartpipe.run`` and ``cartpipe.batch``, for notebooks and scripts.

Both do exactly what ``cartpipe run`` and ``cartpipe batch`` do (the same pipeline
lookup, check, kernels and result document) and return the results as Python objects
instead of printing them. Inputs and params are given by name; a bad pipeline, file or
value raises :class:`cartpipe.UserError` (or a subclass) whose ``str()`` is the one-line
message the command line prints.

Examples
--------
>>> import tempfile, cartpipe
>>> from cartpipe.apps.synth import SpecimenParams, generate_specimen
>>> folder = generate_specimen(SpecimenParams.create("layer", faces=2000, seed=1), tempfile.mkdtemp())
>>> r = cartpipe.run("area", surface=folder / "bone.ply")
>>> list(r.results), r.units["area"], list(r.meshes)
(['area'], 'mm^2', ['surface'])
>>> try:  # an open scan has no volume: the same message as the command line
...     cartpipe.run("solid-volume", cartilage=folder / "cartilage.ply")
... except cartpipe.UserError as error:
...     print(error.step, "|", error.message.split(":")[0])
step 4 (volume) | mesh 'cartilage' is not a closed, consistently oriented surface
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path
from types import SimpleNamespace

from cartpipe.errors import UserError

__all__ = ["run", "batch", "Result", "BatchResult"]


def _pandas():
    try:
        import pandas
    except ImportError:
        raise ImportError("to_frame() needs pandas, which is not installed: pip install pandas "
                          "(or pip install 'cartpipe[pandas]')") from None
    return pandas


def _floats(results: dict) -> dict:
    """Result document entries -> floats (NaN where the document has null: not defined for this input)."""
    return {name: math.nan if entry["value"] is None else float(entry["value"]) for name, entry in results.items()}


def as_trimesh(mesh):
    """A :class:`trimesh.Trimesh` copy of a cartpipe Mesh, fields as vertex/face attributes.

    Vector fields keep their (n, k) shape; the label and history go into ``metadata``.
    """
    import numpy as np
    import trimesh

    tm = trimesh.Trimesh(vertices=np.array(mesh.vertices), faces=np.array(mesh.faces), process=False,
                         validate=False)
    for name, values in mesh.vertex_fields.items():
        tm.vertex_attributes[name] = np.array(values)
    for name, values in mesh.face_fields.items():
        tm.face_attributes[name] = np.array(values)
    tm.metadata.update(label=mesh.label, history=list(mesh.history))
    return tm


def _read_saved(path):
    """A saved mesh file as a trimesh.Trimesh, with the fields a PLY file carries as its attributes."""
    import trimesh

    from cartpipe.errors import MeshFileError
    from cartpipe.meshio import read_ply_fields

    if path.suffix != ".ply":
        return trimesh.load(path, process=False)
    try:
        vertices, faces, vertex_fields, face_fields = read_ply_fields(path)
    except MeshFileError:  # what cartpipe refuses to measure (an empty mesh) is still what was saved
        return trimesh.load(path, process=False)
    tm = trimesh.Trimesh(vertices=vertices, faces=faces, process=False, validate=False)
    tm.vertex_attributes.update(vertex_fields)
    tm.face_attributes.update(face_fields)
    return tm


class Result:
    """What one pipeline run produced.

    Attributes
    ----------
    results : dict of str to float
        The pipeline's results (NaN where a result is not defined for this input).
    units : dict of str to str
        Each result's unit (``mm^3``, ``mm^2``, ``count``...).
    meshes : dict of str to trimesh.Trimesh
        The last mesh each label had during the run (``closed``, ``cartilage``, ``bone``
        for the volume pipeline), per-vertex fields in ``vertex_attributes``.
    document : dict
        The result document, exactly what ``cartpipe run --json`` prints.
    out : Path or None
        Where results.json and saved meshes were written (``out=``), if anywhere.
    """

    def __init__(self, document, meshes=None, out=None):
        self.document = document
        self.results = _floats(document["results"])
        self.units = {name: entry["unit"] for name, entry in document["results"].items()}
        self.meshes = dict(meshes or {})
        self.out = out

    @property
    def warnings(self) -> list:
        return list(self.document["warnings"])

    def to_frame(self):
        """The results as a pandas DataFrame: one row per result, columns ``value`` and ``unit``."""
        pandas = _pandas()
        frame = pandas.DataFrame({"value": list(self.results.values()), "unit": list(self.units.values())},
                                 index=pandas.Index(list(self.results), name="result"))
        return frame

    def __repr__(self):
        from cartpipe.terminal import format_results

        return format_results(self.document)


def _split_values(pipeline, values, *, batch=False):
    """Keyword arguments -> (input bindings, param overrides); an unknown name is a UserError.

    numpy scalars (what a loop over ``np.linspace`` gives) are taken as the Python numbers they hold.
    In a batch every specimen folder binds the inputs: an input given by name is refused, not ignored.
    """
    from cartpipe.registry import did_you_mean

    inputs = {decl.name for decl in pipeline.inputs}
    bindings, overrides = {}, {}
    for name, value in values.items():
        if name in inputs:
            if batch:
                raise UserError(f"{name} is an input of pipeline {pipeline.name}: a batch binds it in every "
                                "specimen folder by its glob, it cannot be given once for all",
                                hint=f"put the file in each specimen folder, or call cartpipe.run per specimen "
                                     f"with {name}=PATH")
            if not isinstance(value, (str, os.PathLike)):
                raise UserError(f"input {name}: give a file path, not a {type(value).__name__}",
                                hint="save the mesh to a file first (e.g. mesh.export('cartilage.ply')) and pass its path")
            bindings[name] = Path(value)
        elif name in pipeline.params:
            overrides[name] = _plain(value)
        else:
            raise UserError(f"pipeline {pipeline.name} has no input or param {name!r}"
                            f"{did_you_mean(name, [*inputs, *pipeline.params])}",
                            hint=f"inputs: {', '.join(inputs) or 'none'}; params: {', '.join(pipeline.params) or 'none'}")
    return bindings, overrides


def _plain(value):
    """A param value with numpy scalars as Python numbers and paths as text (lists element by element)."""
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    item = getattr(value, "item", None)
    if item is not None and getattr(value, "shape", None) == ():  # a numpy scalar or 0-d array
        return item()
    return value


def run(pipeline, specimen=None, /, *, out=None, kernels=(), progress=False, **values) -> Result:
    """Run a pipeline on one specimen, as ``cartpipe run`` does.

    Parameters
    ----------
    pipeline : str or Path
        A built-in pipeline's name (``"volume"``; ``cartpipe pipelines`` lists them) or a YAML file.
    specimen : str or Path, optional
        A specimen folder: each input is bound to the one file matching its glob.
    out : str or Path, optional
        Also write ``results.json`` and the saved meshes there (as ``--out``).
    kernels : sequence of str or Path
        Extra kernel folders (as ``--kernels``).
    progress : bool
        Print one line per step on stderr.
    **values
        Inputs by name (a file path, overriding the specimen folder's file) and params
        by name, with Python values (``d0_mm=2.5``, ``units="m"``; numpy scalars are taken as the
        numbers they hold).

    Returns
    -------
    Result

    Raises
    ------
    cartpipe.UserError
        Bad pipeline, input, param or a kernel refusing its input; ``str(error)`` is the
        message ``cartpipe run`` prints.
    """
    from cartpipe.bindings import bind_folder
    from cartpipe.executor import run_pipeline
    from cartpipe.pipeline import load_pipeline
    from cartpipe.registry import default_registry

    loaded = load_pipeline(pipeline)
    registry = default_registry(tuple(str(k) for k in kernels))
    bindings, overrides = _split_values(loaded, values)
    if specimen is not None:
        if not Path(specimen).is_dir():
            raise UserError(f"{specimen}: not a specimen folder", hint="give the folder, or the files by input name")
        # inputs given by name are not looked for in the folder
        unbound = SimpleNamespace(inputs=[decl for decl in loaded.inputs if decl.name not in bindings])
        bindings = {**bind_folder(unbound, Path(specimen)), **bindings}
    missing = [decl.name for decl in loaded.inputs if decl.name not in bindings]
    if missing:
        names = ", ".join(f"{decl.name}=PATH" for decl in loaded.inputs)
        raise UserError(f"pipeline {loaded.name}: missing input {', '.join(missing)}",
                        hint=f"pass {names}, or a specimen folder as the second argument")
    meshes = {}
    document = run_pipeline(loaded, registry, bindings, overrides, out_dir=None if out is None else Path(out),
                            quiet=not progress, meshes=meshes)
    return Result(document, {label: as_trimesh(mesh) for label, mesh in meshes.items()},
                  None if out is None else Path(out))


class BatchResult:
    """What one batch run produced: one result document per specimen.

    Attributes
    ----------
    results : dict of str to dict of str to float
        Specimen -> result name -> value (specimens that failed have no entry).
    units : dict of str to str
        Result name -> unit.
    documents : dict of str to dict
        Specimen -> its ``results.json`` (what ``cartpipe run --json`` prints).
    status : dict of str to str
        Specimen -> ``ok``, ``failed`` or ``skipped`` (no files matched the inputs).
    errors : dict of str to str
        Specimen -> the one-line error of each specimen that is not ok.
    summary : dict
        ``summary.json``: n, mean, SD, min and max of every result.
    out : Path
        The batch output folder (a temporary one, removed with this object, when
        ``out`` was not given).
    """

    def __init__(self, out, keep_alive=None):
        self.out = Path(out)
        self._keep_alive = keep_alive  # a TemporaryDirectory: removed when this result is
        from cartpipe.batch import RESULTS_CSV, SUMMARY_JSON

        with open(self.out / RESULTS_CSV, newline="") as stream:
            rows = list(csv.DictReader(stream))
        self.status = {row["specimen"]: row["status"] for row in rows}
        self.errors = {row["specimen"]: row["error"] for row in rows if row["status"] != "ok"}
        self.documents = {name: json.loads((self.out / name / "results.json").read_text())
                          for name, status in self.status.items() if status == "ok"}
        self.results = {name: _floats(document["results"]) for name, document in self.documents.items()}
        self.units = {}
        for document in self.documents.values():
            for name, entry in document["results"].items():
                self.units.setdefault(name, entry["unit"])
        self.summary = json.loads((self.out / SUMMARY_JSON).read_text())

    @property
    def ok(self) -> bool:
        """Whether every specimen succeeded."""
        return all(status == "ok" for status in self.status.values())

    @property
    def meshes(self) -> dict:
        """Specimen -> saved file name -> trimesh.Trimesh, read from ``out`` (what the pipeline's ``save`` wrote).

        A PLY file's fields come back in ``vertex_attributes`` and ``face_attributes``, vector fields
        with their components (:func:`cartpipe.meshio.read_ply_fields`), as in :attr:`Result.meshes`.
        """
        return {name: {path.name: _read_saved(path)
                       for path in sorted((self.out / name).iterdir()) if path.suffix in (".ply", ".stl", ".obj", ".off")}
                for name in self.documents}

    def to_frame(self):
        """One row per specimen (index), a column per result (units in :attr:`units`), plus ``status``/``error``."""
        pandas = _pandas()
        rows = [{"specimen": name, "status": status, "error": self.errors.get(name, ""), **self.results.get(name, {})}
                for name, status in self.status.items()]
        return pandas.DataFrame(rows).set_index("specimen")

    def __repr__(self):
        ok = sum(s == "ok" for s in self.status.values())
        return f"<cartpipe BatchResult: {ok} of {len(self.status)} specimens ok, {self.out}>"


def _set_text(value) -> str:
    """A Python value as the YAML text ``--set`` reads back to the same value."""
    return json.dumps(value) if isinstance(value, (bool, int, float, str)) else str(value)


def batch(pipeline, specimens, /, *, out=None, jobs=None, resume=False, kernels=(), progress=False, match=None,
          **params) -> BatchResult:
    """Run a pipeline over every specimen subfolder of ``specimens``, as ``cartpipe batch`` does.

    Parameters
    ----------
    pipeline : str or Path
        A built-in pipeline's name or a YAML file.
    specimens : str or Path
        A folder with one subfolder per specimen (inputs bound by their globs).
    out : str or Path, optional
        The batch output folder; default a temporary folder that lives as long as the result.
    jobs : int, optional
        Parallel specimens (default: the number of cores). Worker processes are spawned:
        in a script, call this under ``if __name__ == "__main__":``.
    resume, kernels, progress
        As ``--resume``, ``--kernels``; progress lines on stderr.
    match : dict of str to str, optional
        Input name -> file-name pattern in each specimen folder, instead of the pipeline's
        glob (as ``--match``), e.g. ``{"cartilage": "*_fc_*", "bone": "*femur*"}``.
    **params
        Pipeline params by name.

    Returns
    -------
    BatchResult
        Specimens that fail are recorded in ``status``/``errors``, not raised.

    Raises
    ------
    cartpipe.UserError
        Bad pipeline, param or folder.
    """
    from cartpipe import batch as batch_command
    from cartpipe.pipeline import load_pipeline

    loaded = load_pipeline(pipeline)
    _, overrides = _split_values(loaded, dict(params), batch=True)
    keep_alive = None
    if out is None:
        keep_alive = tempfile.TemporaryDirectory(prefix="cartpipe-batch-")
        out = keep_alive.name
    argv = [str(loaded.path), str(specimens), "--out", str(out)]
    argv += [] if jobs is None else ["-j", str(int(jobs))]
    argv += ["--resume"] if resume else []
    for name, glob in (match or {}).items():
        argv += ["--match", f"{name}={glob}"]
    for directory in kernels:
        argv += ["--kernels", str(directory)]
    for name, value in overrides.items():
        argv += ["--set", f"{name}={_set_text(value)}"]
    parser = argparse.ArgumentParser(prog="cartpipe batch")
    batch_command.configure_parser(parser)
    args = parser.parse_args(argv)
    with contextlib.ExitStack() as stack:
        if not progress:  # the progress lines and the CLI's summary table; `.summary` holds the latter
            stack.enter_context(contextlib.redirect_stderr(io.StringIO()))
            stack.enter_context(contextlib.redirect_stdout(io.StringIO()))
        batch_command.run(args)
    return BatchResult(out, keep_alive)
