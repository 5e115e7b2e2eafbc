"""Running a checked pipeline: the stack machine, timings, staged outputs, the result document."""

from __future__ import annotations

import errno
import os
import platform
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import cartpipe
from cartpipe.check import check
from cartpipe.context import KernelContext, specimen_name
from cartpipe.errors import KernelError, UserError
from cartpipe.meshio import check_input_file, file_sha256
from cartpipe.outdir import RESULT_FILE, OutputFolder
from cartpipe.stack import Stack, StackError
from cartpipe.values import Mesh, Scalar

__all__ = ["RESULT_FILE", "run_pipeline"]


# Writing outputs can fail for reasons of the machine, not of cartpipe: exit 2, not a bug report.
_ENVIRONMENT_ERRNOS = {errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC), errno.EROFS, errno.EACCES,
                       errno.EPERM, errno.EFBIG}


class _PeakMemory:
    """Peak resident memory of this process during a block, in MB.

    The process high-water mark (VmHWM) is never reset, so ``time -v`` and ``getrusage``
    still see the true peak. When the block raises the high-water mark, its new value is
    the block's exact peak; otherwise the peak is the largest resident size sampled every
    ``SAMPLE_SECONDS`` by a helper thread (a lower bound that can miss a spike shorter
    than that).
    """

    SAMPLE_SECONDS = 0.01

    def __enter__(self):
        import threading

        self.hwm_before = _peak_rss_mb()
        self.sampled = _current_rss_mb()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, name="cartpipe-memory-sampler", daemon=True)
        self._thread.start()
        return self

    def _sample(self):
        while not self._stop.wait(self.SAMPLE_SECONDS):
            self.sampled = max(self.sampled, _current_rss_mb())

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        hwm_after = _peak_rss_mb()
        self.sampled = max(self.sampled, _current_rss_mb())
        self.peak_mb = hwm_after if hwm_after > self.hwm_before else self.sampled
        return False


def _current_rss_mb() -> float:
    try:
        with open("/proc/self/statm") as handle:
            return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, AttributeError):
        return 0.0


def _peak_rss_mb() -> float:
    try:
        with open("/proc/self/status") as handle:
            for line in handle:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, Path):
        value = str(value)
    if isinstance(value, str):
        return _valid_text(value)
    return value


def _valid_text(text: str) -> str:
    """A file name that is not UTF-8 (Python keeps its bytes as lone surrogates, which strict
    JSON readers refuse) is recorded with those bytes written as ``\\xNN``."""
    try:
        text.encode("utf-8")
        return text
    except UnicodeEncodeError:
        return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


def run_pipeline(pipeline, registry, bindings, overrides=None, out_dir=None, quiet=False, meshes=None):
    """Check and run a pipeline on bound input files.

    Parameters
    ----------
    pipeline : cartpipe.pipeline.Pipeline
    registry : cartpipe.registry.Registry
    bindings : dict
        Input name -> file path, for every declared input.
    overrides : dict, optional
        ``--set`` values.
    out_dir : Path, optional
        Where ``results.json`` and saved meshes go; written only if the run succeeds.
    quiet : bool
        No progress lines on stderr.
    meshes : dict, optional
        Filled with the last mesh each label had (every mesh a step pushed), for the Python API.

    Returns
    -------
    dict
        The result document (see README, "Result document").

    Raises
    ------
    UserError
        Bad pipeline, parameters, inputs or a kernel refusing its input (exit code 2).
    """
    missing = [decl.name for decl in pipeline.inputs if decl.name not in bindings]
    if missing:
        as_params = [name for name in missing if name in (overrides or {})]
        if as_params:
            # `--set cartilage=FILE` binds nothing: inputs are given without --set.
            raise UserError(f"--set {as_params[0]}: {as_params[0]} is an input, not a param",
                            file=pipeline.path, hint="give inputs without --set, as NAME=PATH: "
                            + " ".join(f"{name}=FILE" for name in missing))
        raise UserError(f"missing input {', '.join(missing)}", file=pipeline.path,
                        hint="give one file per input, in order or as NAME=PATH: "
                             + " ".join(decl.name for decl in pipeline.inputs))
    inputs = {}
    for decl in pipeline.inputs:
        path = Path(bindings[decl.name])
        try:
            check_input_file(path, f"input {decl.name}")
        except UserError as exc:
            raise exc.located(file=pipeline.path, line=decl.line)
        inputs[decl.name] = {"path": str(path), "sha256": file_sha256(path)}
    result = check(pipeline, registry, overrides, {k: str(v) for k, v in bindings.items()})
    result.raise_first()

    folder = None
    if out_dir is not None:
        out_dir = Path(out_dir)
        folder = OutputFolder(out_dir)
        input_files = {Path(info["path"]).resolve(): name for name, info in inputs.items()}
        for step, path in planned_outputs(result):
            try:
                folder.check_paths([path])
                target = (out_dir / path).resolve()
                if target in input_files:
                    raise UserError(f"output path {path!r} is the input file of {input_files[target]} ({target})",
                                    hint="save under another name or choose another --out; inputs are never "
                                         "overwritten")
            except UserError as exc:
                raise exc.located(file=pipeline.path, line=step.param_lines.get("path", step.line),
                                  step=step.title)
        folder.prepare()
    try:
        document = _jsonable(_execute(pipeline, result, inputs, folder and folder.staging, out_dir, quiet,
                                            {} if meshes is None else meshes))
        if folder is not None:
            folder.publish(document)
        return document
    finally:
        if folder is not None:
            folder.discard()


def planned_outputs(result) -> list:
    """(step, path) of every output file (``save`` paths), known before anything runs."""
    return [(resolved.step, resolved.params[param.name]) for resolved in result.steps if resolved.params
            for param in resolved.spec.params
            if param.writes and isinstance(resolved.params.get(param.name), str)]


def _execute(pipeline, result, inputs, staging, out_dir, quiet, meshes):
    stack = Stack()
    pushed = {}
    step_records = []
    warnings = []
    started = time.perf_counter()
    total = len(result.steps)
    process_peak_mb = _peak_rss_mb()
    for resolved in result.steps:
        step, spec = resolved.step, resolved.spec
        ctx = KernelContext(step=step.title, pipeline_dir=pipeline.path.parent, staging_dir=staging,
                            out_dir=out_dir, quiet=quiet, specimen=specimen_name(inputs))
        if not quiet:
            print(f"cartpipe: [{step.index}/{total}] {spec.name} ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        with _PeakMemory() as memory:
            try:
                produced = _run_step(stack, spec, resolved, ctx)
            except StackError as exc:
                raise KernelError(str(exc), hint=exc.hint).located(
                    file=pipeline.path, line=step.line, step=step.title) from None
            except UserError as exc:
                raise exc.located(file=pipeline.path, line=step.line, step=step.title)
            except OSError as exc:
                if exc.errno not in _ENVIRONMENT_ERRNOS:
                    raise
                raise UserError(f"cannot write {exc.filename or 'an output file'}: {exc.strerror}",
                                file=pipeline.path, line=step.line, step=step.title,
                                hint="free disk space or choose another --out") from None
        seconds = time.perf_counter() - t0
        process_peak_mb = max(process_peak_mb, memory.peak_mb)
        scalars = [v for v in produced if isinstance(v, Scalar)]
        meshes.update((m.label, m) for m in produced if isinstance(m, Mesh))
        for scalar in scalars:
            pushed[scalar.name] = scalar
        warnings += [f"{step.title}: {w}" for w in ctx.warnings]
        step_records.append({
            "index": step.index,
            "kernel": spec.name,
            "line": step.line,
            "params": _jsonable(resolved.params),
            "seconds": round(seconds, 6),
            "peak_memory_mb": round(memory.peak_mb, 1),
            "pushed": {s.name: s.as_json() for s in scalars},
            "meshes": [m.describe() for m in produced if isinstance(m, Mesh)],
            "report": _jsonable(ctx.report),
            "saved": [str(p) for p in ctx.saved],
        })
        if not quiet:
            print(f"cartpipe: [{step.index}/{total}] {spec.name} done in {seconds:.3f} s", file=sys.stderr)
    names = pipeline.results if pipeline.results is not None else list(pushed)
    return {
        "cartpipe_version": cartpipe.__version__,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "pipeline": {"name": pipeline.name, "path": str(pipeline.path), "sha256": pipeline.sha256},
        "params": _jsonable({k: v for k, v in result.variables.items() if k in pipeline.params}),
        "inputs": inputs,
        "results": {name: pushed[name].as_json() for name in names},
        "steps": step_records,
        "warnings": warnings,
        "seconds_total": round(time.perf_counter() - started, 6),
        "peak_memory_mb": round(max(process_peak_mb, _peak_rss_mb()), 1),
        "platform": {"python": platform.python_version(), "machine": platform.machine(),
                     "numpy": np.__version__},
    }


def _run_step(stack, spec, resolved, ctx):
    """One kernel call on the live stack; returns the values it pushed."""
    if spec.stack_word:
        spec.func(stack, **resolved.params)
        return []
    args = stack.take(spec)
    returned = spec.func(ctx, *args, **resolved.params)
    if len(spec.pushes) == 1:
        returned = (returned,)
    elif not spec.pushes:
        returned = ()
    returned = tuple(returned)
    if len(returned) != len(spec.pushes):
        raise RuntimeError(f"kernel {spec.name} returned {len(returned)} values, declares {len(spec.pushes)}")
    produced = []
    for port, name, value in zip(spec.pushes, resolved.outputs, returned):
        if port.kind is Mesh:
            if not isinstance(value, Mesh):
                raise RuntimeError(f"kernel {spec.name} output {port.name} is {type(value).__name__}, not Mesh")
            if name != port.name:
                value = value.replace(label=name)
        else:
            # + 0.0 turns -0.0 (e.g. the max of an empty set of negated overlaps) into 0.0
            value = Scalar(name, float(value.value if isinstance(value, Scalar) else value) + 0.0, port.unit)
        stack.push(value)
        produced.append(value)
    return produced
