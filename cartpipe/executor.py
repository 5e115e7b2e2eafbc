"""Running a checked pipeline: the stack machine, timings, staged outputs, the result document."""

from __future__ import annotations

import json
import os
import platform
import shutil
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import cartpipe
from cartpipe.check import check
from cartpipe.context import KernelContext
from cartpipe.errors import KernelError, UserError
from cartpipe.meshio import atomic_write, file_sha256
from cartpipe.stack import Stack, StackError
from cartpipe.values import Mesh, Scalar

RESULT_FILE = "results.json"


class _PeakMemory:
    """Peak resident memory of this process during a block, in MB (Linux: VmHWM reset per step)."""

    def __enter__(self):
        self.resettable = _reset_peak_rss()
        return self

    def __exit__(self, *exc):
        self.peak_mb = _peak_rss_mb()
        return False


def _reset_peak_rss() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as handle:
            handle.write("5")
        return True
    except OSError:
        return False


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
        return str(value)
    return value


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
        raise UserError(f"missing input {', '.join(missing)}", file=pipeline.path,
                        hint="give one file per input, in order or as NAME=PATH: "
                             + " ".join(decl.name for decl in pipeline.inputs))
    inputs = {}
    for decl in pipeline.inputs:
        path = Path(bindings[decl.name])
        if not path.is_file():
            raise UserError(f"input {decl.name}: file not found: {path}")
        inputs[decl.name] = {"path": str(path), "sha256": file_sha256(path)}
    result = check(pipeline, registry, overrides, {k: str(v) for k, v in bindings.items()})
    result.raise_first()

    staging = None
    if out_dir is not None:
        out_dir = Path(out_dir)
        parent = out_dir.resolve().parent
        parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.cartpipe-", dir=parent))
    try:
        document = _execute(pipeline, result, inputs, staging, out_dir, quiet, {} if meshes is None else meshes)
        if out_dir is not None:
            _publish(staging, out_dir, document)
        return document
    finally:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)


def _execute(pipeline, result, inputs, staging, out_dir, quiet, meshes):
    stack = Stack()
    pushed = {}
    step_records = []
    warnings = []
    started = time.perf_counter()
    total = len(result.steps)
    # Each step resets the kernel's high-water mark, so the run's peak is the largest step peak.
    process_peak_mb = _peak_rss_mb()
    for resolved in result.steps:
        step, spec = resolved.step, resolved.spec
        ctx = KernelContext(step=step.title, pipeline_dir=pipeline.path.parent, staging_dir=staging,
                            out_dir=out_dir, quiet=quiet)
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
            value = Scalar(name, float(value.value if isinstance(value, Scalar) else value), port.unit)
        stack.push(value)
        produced.append(value)
    return produced


def _publish(staging, out_dir, document):
    """Move staged files into ``out_dir`` and write results.json last (each rename atomic)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for source in sorted(p for p in staging.rglob("*") if p.is_file()):
        target = out_dir / source.relative_to(staging)
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(source, target)
    with atomic_write(out_dir / RESULT_FILE, "w") as stream:
        json.dump(document, stream, indent=2)
        stream.write("\n")
