"""``cartpipe batch``: one pipeline over every specimen folder, in parallel, resumable.

Every subfolder of SPECIMENS_DIR is a specimen; its files bind to the pipeline's
inputs by their globs. Each specimen writes ``OUT/<specimen>/results.json`` (the
same document as ``cartpipe run --json``); ``OUT/results.csv`` (one row per
specimen) and ``OUT/summary.json`` (mean, SD, min, max per result) are rewritten
atomically as specimens finish. Exit code 0 when every specimen succeeded, 3 when
any failed or was skipped, 2 for a bad pipeline or arguments.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from cartpipe.errors import UserError
from cartpipe.meshio import atomic_write, file_sha256

EXIT_SOME_FAILED = 3
RESULTS_CSV = "results.csv"
SUMMARY_JSON = "summary.json"


@dataclass
class Specimen:
    name: str
    folder: Path
    bindings: dict | None
    binding_error: str | None = None


def configure_parser(parser):
    parser.add_argument("pipeline", help="pipeline YAML file")
    parser.add_argument("specimens", metavar="SPECIMENS_DIR", help="folder with one subfolder per specimen")
    parser.add_argument("--out", required=True, metavar="OUT", help="output folder")
    parser.add_argument("-j", "--jobs", type=int, default=os.cpu_count() or 1, metavar="N",
                        help="parallel specimens (default: number of cores)")
    parser.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a pipeline param")
    parser.add_argument("--resume", action="store_true",
                        help="skip specimens whose results.json has the same pipeline hash, params and input hashes")
    parser.add_argument("--executor", choices=("local", "dask"), default="local",
                        help="local processes, or a Dask distributed cluster (pip install cartpipe[dask])")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="Dask scheduler, e.g. tcp://host:8786 (default: a LocalCluster with -j workers)")
    parser.add_argument("--kernels", action="append", metavar="DIR", help="also load kernels from DIR")


def discover(pipeline, folder) -> list:
    """Specimen subfolders of ``folder`` (sorted), each bound to the pipeline's inputs or with the reason it is not."""
    from cartpipe.cli import bind_folder

    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"{folder}: not a folder of specimen folders")
    specimens = []
    for sub in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        try:
            specimens.append(Specimen(sub.name, sub, bind_folder(pipeline, sub)))
        except UserError as exc:
            specimens.append(Specimen(sub.name, sub, None, str(exc)))
    if not specimens:
        raise UserError(f"{folder}: no specimen subfolders found")
    return specimens


def run_specimen(pipeline_path, name, bindings, overrides, out_dir, kernel_dirs):
    """Run one specimen; never raises. Returns the row for results.csv (a dict)."""
    from cartpipe.executor import run_pipeline
    from cartpipe.pipeline import load_pipeline
    from cartpipe.registry import default_registry

    started = time.perf_counter()
    row = {"specimen": name, "status": "ok", "error": "", "results": {}}
    try:
        pipeline = load_pipeline(pipeline_path)
        document = run_pipeline(pipeline, default_registry(kernel_dirs), bindings, overrides,
                                out_dir=Path(out_dir), quiet=True)
        row["results"] = document["results"]
    except UserError as exc:
        row.update(status="failed", error=str(exc))
    except Exception as exc:  # one broken specimen must not stop a batch of hundreds
        row.update(status="failed", error=f"internal error: {type(exc).__name__}: {exc}")
    row["seconds"] = round(time.perf_counter() - started, 3)
    return row


def is_up_to_date(result_file, pipeline, params, bindings) -> bool:
    """Whether ``result_file`` was made by this pipeline, these params and these exact input files."""
    try:
        document = json.loads(Path(result_file).read_text())
    except (OSError, ValueError):
        return False
    if document.get("pipeline", {}).get("sha256") != pipeline.sha256 or document.get("params") != params:
        return False
    recorded = document.get("inputs", {})
    return set(recorded) == set(bindings) and all(
        recorded[name].get("sha256") == file_sha256(path) for name, path in bindings.items())


def summarize(rows, units) -> dict:
    """Per-result n, mean, SD (n-1), min and max over the successful specimens (the papers' mean +- SD)."""
    summary = {}
    for name, unit in units.items():
        values = np.array([r["results"][name]["value"] for r in rows
                           if r["status"] == "ok" and r["results"].get(name, {}).get("value") is not None], float)
        summary[name] = {
            "unit": unit,
            "n": int(values.size),
            "mean": float(values.mean()) if values.size else None,
            "sd": float(values.std(ddof=1)) if values.size > 1 else None,
            "min": float(values.min()) if values.size else None,
            "max": float(values.max()) if values.size else None,
        }
    return summary


class BatchTables:
    """results.csv and summary.json, rewritten atomically whenever a specimen finishes."""

    def __init__(self, out_dir, pipeline, specimens):
        self.out_dir = out_dir
        self.pipeline = pipeline
        self.rows = {s.name: {"specimen": s.name, "status": "pending", "error": "", "seconds": "", "results": {}}
                     for s in specimens}
        self.units = {}

    def record(self, row):
        self.rows[row["specimen"]] = row
        for name, result in row["results"].items():
            self.units.setdefault(name, result["unit"])
        self.write()

    def result_names(self):
        declared = self.pipeline.results or []
        return declared + [n for n in self.units if n not in declared]

    def write(self):
        names = self.result_names()
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(["specimen", "status", "error", "seconds"]
                        + [f"{n} [{self.units.get(n, '')}]" for n in names])
        for row in self.rows.values():
            values = [row["results"].get(n, {}).get("value") for n in names]
            writer.writerow([row["specimen"], row["status"], row["error"], row["seconds"]]
                            + ["" if v is None else repr(float(v)) for v in values])
        with atomic_write(self.out_dir / RESULTS_CSV, "w") as stream:
            stream.write(buffer.getvalue())
        counts = {status: sum(r["status"] == status for r in self.rows.values())
                  for status in ("ok", "failed", "skipped", "pending")}
        summary = {"pipeline": {"name": self.pipeline.name, "sha256": self.pipeline.sha256},
                   "specimens": counts,
                   "results": summarize(list(self.rows.values()), {n: self.units.get(n, "") for n in names})}
        with atomic_write(self.out_dir / SUMMARY_JSON, "w") as stream:
            json.dump(summary, stream, indent=2)
            stream.write("\n")


class Progress:
    """One status line on stderr: done / failed / remaining, elapsed and estimated time left."""

    def __init__(self, total, quiet=False):
        self.total, self.done, self.failed = total, 0, 0
        self.started = time.perf_counter()
        self.tty = sys.stderr.isatty()
        self.quiet = quiet

    def update(self, row):
        self.done += row["status"] == "ok"
        self.failed += row["status"] != "ok"
        finished = self.done + self.failed
        elapsed = time.perf_counter() - self.started
        left = elapsed / finished * (self.total - finished) if finished else math.nan
        line = (f"cartpipe batch: {self.done} done, {self.failed} failed, {self.total - finished} remaining "
                f"| {elapsed:.0f} s elapsed, ~{left:.0f} s left | {row['specimen']}: {row['status']}")
        if not self.quiet:
            print(("\r" + line + "\x1b[K") if self.tty else line, end="" if self.tty else "\n", file=sys.stderr,
                  flush=True)

    def close(self):
        if self.tty and not self.quiet:
            print(file=sys.stderr)


def _submitter(args, jobs):
    """(submit, as_completed, shutdown) for the chosen executor; both kinds of future have .result()."""
    if args.executor == "dask":
        try:
            from distributed import Client, LocalCluster
            from distributed import as_completed as dask_as_completed
        except ImportError:
            raise UserError("--executor dask needs Dask distributed", hint="pip install 'cartpipe[dask]'") from None
        if args.scheduler:
            client = Client(args.scheduler)
            cluster = None
        else:
            cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)

        def shutdown():
            client.close()
            if cluster is not None:
                cluster.close()

        return (lambda fn, *a: client.submit(fn, *a, pure=False)), dask_as_completed, shutdown
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"))
    return pool.submit, as_completed, (lambda: pool.shutdown(cancel_futures=True))


def _remove_stale_staging(out_dir):
    """Staging folders of runs killed mid-specimen (``.<name>.cartpipe-*``) hold nothing finished."""
    for stale in out_dir.glob(".*.cartpipe-*"):
        if stale.is_dir():
            shutil.rmtree(stale, ignore_errors=True)


def run(args) -> int:
    from cartpipe.check import check, parse_overrides
    from cartpipe.pipeline import load_pipeline
    from cartpipe.registry import default_registry

    pipeline = load_pipeline(args.pipeline)
    overrides = parse_overrides(args.set)
    kernel_dirs = tuple(args.kernels or ())
    static = check(pipeline, default_registry(kernel_dirs), overrides)
    static.raise_first()
    params = {k: v for k, v in static.variables.items() if k in pipeline.params}
    if args.jobs < 1:
        raise UserError("-j must be at least 1")
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    _remove_stale_staging(out_dir)
    specimens = discover(pipeline, args.specimens)
    tables = BatchTables(out_dir, pipeline, specimens)
    progress = Progress(len(specimens))

    to_run = []
    for specimen in specimens:
        result_file = out_dir / specimen.name / "results.json"
        if specimen.bindings is None:
            row = {"specimen": specimen.name, "status": "skipped", "error": specimen.binding_error,
                   "seconds": 0, "results": {}}
        elif args.resume and is_up_to_date(result_file, pipeline, params, specimen.bindings):
            row = {"specimen": specimen.name, "status": "ok", "error": "", "seconds": 0,
                   "results": json.loads(result_file.read_text())["results"]}
        else:
            to_run.append(specimen)
            continue
        tables.rows[specimen.name] = row
        progress.update(row)
    for row in tables.rows.values():
        for name, result in row["results"].items():
            tables.units.setdefault(name, result["unit"])
    tables.write()

    if to_run:
        submit, completed, shutdown = _submitter(args, min(args.jobs, len(to_run)))
        try:
            futures = [submit(run_specimen, str(pipeline.path.resolve()), s.name,
                              {k: str(Path(v).resolve()) for k, v in s.bindings.items()}, overrides,
                              str(out_dir.resolve() / s.name), kernel_dirs) for s in to_run]
            for future in completed(futures):
                row = future.result()
                tables.record(row)
                progress.update(row)
        finally:
            shutdown()
    progress.close()
    failed = [r for r in tables.rows.values() if r["status"] != "ok"]
    print(f"cartpipe batch: {len(tables.rows) - len(failed)} of {len(tables.rows)} specimens ok; "
          f"table: {out_dir / RESULTS_CSV}", file=sys.stderr)
    for row in failed:
        print(f"  {row['specimen']}: {row['status']}: {row['error']}", file=sys.stderr)
    return EXIT_SOME_FAILED if failed else 0


class _CallableModule(type(sys)):
    """This module, called as ``cartpipe.batch(...)``, is the Python API :func:`cartpipe.api.batch`.

    The import system sets ``cartpipe.batch`` to this module whenever it is imported, so the
    API function cannot live under that name beside it: the module itself is callable.
    """

    def __call__(self, *args, **kwargs):
        from cartpipe.api import batch

        return batch(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
