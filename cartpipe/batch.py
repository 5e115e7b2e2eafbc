"""``cartpipe batch``: one pipeline over every specimen folder, in parallel, resumable.

Every subfolder of SPECIMENS_DIR is a specimen; its files bind to the pipeline's
inputs by their globs. Each specimen writes ``OUT/<specimen>/results.json`` (the
same document as ``cartpipe run --json``); ``OUT/results.csv`` (one row per
specimen), with ``--long-csv`` also ``OUT/results_long.csv`` (one row per specimen
and result, for R or pandas), and ``OUT/summary.json`` (n, mean, SD, min, max and
CoV per result) are rewritten atomically as specimens finish. At the end the same
summary is printed as a table like Ateshian et al. 1991, Table 6 (mean +- SD over
the specimens). Exit code 0 when every specimen succeeded, 3 when any failed or was
skipped, 2 for a bad pipeline or arguments.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from cartpipe.errors import UserError
from cartpipe.meshio import atomic_write, file_sha256
from cartpipe.outdir import FolderLock

EXIT_SOME_FAILED = 3
RESULTS_CSV = "results.csv"
LONG_CSV = "results_long.csv"
SUMMARY_JSON = "summary.json"
COUNT_UNIT = "count"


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
    parser.add_argument("--match", action="append", metavar="NAME=GLOB",
                        help="bind input NAME to the file matching GLOB in each specimen folder, instead of the "
                             "pipeline's glob (e.g. --match cartilage='*_fc_*' --match bone='*femur*')")
    parser.add_argument("--resume", action="store_true",
                        help="skip specimens whose results.json has the same pipeline hash, params and input hashes")
    parser.add_argument("--executor", choices=("local", "dask"), default="local",
                        help="local processes, or a Dask distributed cluster (pip install cartpipe[dask])")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="Dask scheduler, e.g. tcp://host:8786 (default: a LocalCluster with -j workers)")
    parser.add_argument("--kernels", action="append", metavar="DIR", help="also load kernels from DIR")
    parser.add_argument("--long-csv", action="store_true",
                        help=f"also write OUT/{LONG_CSV}: one row per specimen and result "
                             "(specimen, status, result, value, unit), the tidy layout R and pandas read")


def parse_matches(pipeline, items) -> dict:
    """``--match NAME=GLOB`` items -> {input name: glob}, each name a declared input and each glob relative.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> pipeline = SimpleNamespace(inputs=[SimpleNamespace(name="cartilage"), SimpleNamespace(name="bone")])
    >>> parse_matches(pipeline, ["cartilage=*_fc_*"])
    {'cartilage': '*_fc_*'}
    """
    names = [decl.name for decl in pipeline.inputs]
    globs = {}
    for item in items or ():
        name, sep, glob = item.partition("=")
        if not sep or name not in names:
            raise UserError(f"--match {item}: expected NAME=GLOB with NAME one of the pipeline's inputs "
                            f"({', '.join(names) or 'none'})")
        parts = glob.replace("\\", "/").split("/")
        if not glob.strip() or glob.startswith(("/", "~")) or ".." in parts or (len(glob) > 1 and glob[1] == ":"):
            raise UserError(f"--match {item}: the glob must be a non-empty pattern of file names inside each "
                            "specimen folder", hint="e.g. --match cartilage='*_fc_*.stl'")
        if name in globs:
            raise UserError(f"--match gives input {name} twice")
        globs[name] = glob
    return globs


def discover(pipeline, folder, globs=None) -> list:
    """Specimen subfolders of ``folder`` (sorted), each bound to the pipeline's inputs or with the reason it is not.

    ``globs``: {input name: glob} replacing the pipeline's globs (``--match``).
    """
    from cartpipe.bindings import bind_folder

    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"{folder}: not a folder of specimen folders")
    specimens = []
    for sub in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        try:
            specimens.append(Specimen(sub.name, sub, bind_folder(pipeline, sub, batch=True, globs=globs)))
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
    # Says that this specimen started, for the batch to tell it from the ones a dead worker never began.
    with contextlib.suppress(OSError):
        _started_marker(Path(out_dir)).touch()
    row = {"specimen": name, "status": "ok", "error": "", "results": {}}
    try:
        pipeline = load_pipeline(pipeline_path)
        document = run_pipeline(pipeline, default_registry(kernel_dirs), bindings, overrides,
                                out_dir=Path(out_dir), quiet=True)
        row["results"] = document["results"]
        row["warnings"] = document.get("warnings", [])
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


def summarize(rows, units, without_cov=()) -> dict:
    """Per-result n, mean, SD (n-1), min, max and CoV (SD / mean, %) over the successful specimens.

    The papers' mean +- SD over specimens (Ateshian et al. 1991, Table 6). Results named in
    ``without_cov`` (coordinates, signed changes: their kernels' outputs declare ``ratio=False``)
    get no CoV: their mean depends on the frame or crosses zero.
    """
    summary = {}
    for name, unit in units.items():
        values = np.array([r["results"][name]["value"] for r in rows
                           if r["status"] == "ok" and r["results"].get(name, {}).get("value") is not None], float)
        mean = float(values.mean()) if values.size else None
        sd = float(values.std(ddof=1)) if values.size > 1 else None
        summary[name] = {
            "unit": unit,
            "n": int(values.size),
            "mean": mean,
            "sd": sd,
            "min": float(values.min()) if values.size else None,
            "max": float(values.max()) if values.size else None,
            "cov": 100.0 * sd / abs(mean) if sd is not None and mean and name not in without_cov else None,
        }
    return summary


def format_value(value, unit) -> str:
    """A result for the CSV files: counts as integers, other values with every digit (repr).

    Examples
    --------
    >>> format_value(8656.0, "count"), format_value(2.5, "mm"), format_value(None, "mm")
    ('8656', '2.5', '')
    """
    if value is None:
        return ""
    value = float(value)
    if unit == COUNT_UNIT and value.is_integer():
        return str(int(value))
    return repr(value)


def _significant(value, digits=4) -> str:
    if value is None:
        return "-"
    return f"{value:.{digits}g}" if abs(value) < 10 ** digits else f"{value:.0f}"


def summary_table(summary, n_specimens) -> str:
    """The summary as a text table: one line per result, mean +- SD, min, max, CoV over the specimens.

    Examples
    --------
    >>> print(summary_table({"volume": {"unit": "mm^3", "n": 2, "mean": 1.5, "sd": 0.7071, "min": 1.0,
    ...                                  "max": 2.0, "cov": 47.14}}, 3))
    summary over 2 of 3 specimens (mean +- SD, CoV = SD / mean)
    result  unit  n  mean +- SD     min  max  CoV %
    volume  mm^3  2  1.5 +- 0.7071  1    2    47.1
    """
    header = ("result", "unit", "n", "mean +- SD", "min", "max", "CoV %")
    lines = []
    for name, stats in summary.items():
        count = stats["unit"] == COUNT_UNIT
        extreme = (lambda v: format_value(v, COUNT_UNIT)) if count else _significant
        lines.append((name, stats["unit"], str(stats["n"]),
                      f"{_significant(stats['mean'])} +- {_significant(stats['sd'])}",
                      extreme(stats["min"]) if stats["min"] is not None else "-",
                      extreme(stats["max"]) if stats["max"] is not None else "-",
                      f"{stats['cov']:.1f}" if stats["cov"] is not None else "-"))
    widths = [max(len(row[i]) for row in [header] + lines) for i in range(len(header))]
    n_ok = max((stats["n"] for stats in summary.values()), default=0)
    text = [f"summary over {n_ok} of {n_specimens} specimens (mean +- SD, CoV = SD / mean)"]
    text += ["  ".join(cell.ljust(width) for cell, width in zip(row, widths)).rstrip() for row in [header] + lines]
    return "\n".join(text)


class BatchTables:
    """results.csv and summary.json, rewritten atomically whenever a specimen finishes."""

    def __init__(self, out_dir, pipeline, specimens, long_csv=False, without_cov=(), units=None, globs=None):
        self.out_dir = out_dir
        self.pipeline = pipeline
        self.without_cov = frozenset(without_cov)
        self.long_csv = long_csv
        self.summary = {"results": {}}
        self.rows = {s.name: {"specimen": s.name, "status": "pending", "error": "", "seconds": "", "results": {}}
                     for s in specimens}
        # The units the pipeline declares: the table's header has them before any specimen succeeds.
        self.units = dict(units or {})
        self.globs = dict(globs or {})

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
        # The warnings are the row's: a run that warned (files swapped?) is not a plain "ok" in the table.
        writer.writerow(["specimen", "status", "error", "seconds"]
                        + [f"{n} [{self.units.get(n, '')}]" for n in names] + ["warnings"])
        for row in self.rows.values():
            values = [row["results"].get(n, {}).get("value") for n in names]
            writer.writerow([row["specimen"], row["status"], row["error"], row["seconds"]]
                            + [format_value(v, self.units.get(n, "")) for v, n in zip(values, names)]
                            + [" | ".join(row.get("warnings", []))])
        with atomic_write(self.out_dir / RESULTS_CSV, "w") as stream:
            stream.write(buffer.getvalue())
        if self.long_csv:
            self.write_long(names)
        counts = {status: sum(r["status"] == status for r in self.rows.values())
                  for status in ("ok", "failed", "skipped", "pending")}
        summary = {"pipeline": {"name": self.pipeline.name, "sha256": self.pipeline.sha256},
                   "match": self.globs,
                   "specimens": counts,
                   "results": summarize(list(self.rows.values()), {n: self.units.get(n, "") for n in names},
                                        self.without_cov)}
        with atomic_write(self.out_dir / SUMMARY_JSON, "w") as stream:
            json.dump(summary, stream, indent=2)
            stream.write("\n")
        self.summary = summary

    def write_long(self, names):
        """results_long.csv: one row per finished specimen and result; value empty where there is none."""
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(["specimen", "status", "result", "value", "unit"])
        for row in self.rows.values():
            if row["status"] == "pending":
                continue
            for name in names:
                unit = self.units.get(name, "")
                writer.writerow([row["specimen"], row["status"], name,
                                 format_value(row["results"].get(name, {}).get("value"), unit), unit])
        with atomic_write(self.out_dir / LONG_CSV, "w") as stream:
            stream.write(buffer.getvalue())


class Progress:
    """One status line on stderr: done / failed / remaining, elapsed and estimated time left."""

    def __init__(self, total, quiet=False):
        self.total, self.done, self.failed, self.skipped = total, 0, 0, 0
        self.started = time.perf_counter()
        self.tty = sys.stderr.isatty()
        self.quiet = quiet

    def update(self, row):
        self.done += row["status"] == "ok"
        self.skipped += row["status"] == "skipped"
        self.failed += row["status"] not in ("ok", "skipped")
        finished = self.done + self.failed + self.skipped
        elapsed = time.perf_counter() - self.started
        left = elapsed / finished * (self.total - finished) if finished else math.nan
        skipped = f"{self.skipped} skipped, " if self.skipped else ""
        line = (f"cartpipe batch: {self.done} done, {self.failed} failed, {skipped}{self.total - finished} remaining "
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
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"),
                               initializer=watch_parent, initargs=(os.getpid(),))
    return pool.submit, as_completed, (lambda: pool.shutdown(cancel_futures=True))


# How often a worker checks that its batch is still alive; a worker whose parent was
# killed exits within this time instead of finishing the batch alone and never exiting.
WATCHDOG_SECONDS = 0.5


def watch_parent(parent_pid):
    """In a pool worker: exit at once when the batch process that started it is gone."""
    import threading

    from cartpipe.outdir import pid_alive

    def watch():
        while True:
            time.sleep(WATCHDOG_SECONDS)
            if os.getppid() != parent_pid or not pid_alive(parent_pid):
                os._exit(EXIT_SOME_FAILED)

    threading.Thread(target=watch, name="cartpipe-parent-watchdog", daemon=True).start()


def _remove_stale_staging(out_dir):
    """Staging folders of runs killed mid-specimen (``.<name>.cartpipe-*``) hold nothing finished."""
    for stale in out_dir.glob(".*.cartpipe-*"):
        if stale.is_dir():
            shutil.rmtree(stale, ignore_errors=True)
        elif stale.name.endswith(STARTED_SUFFIX):
            stale.unlink(missing_ok=True)


STARTED_SUFFIX = ".cartpipe-started"


def _started_marker(specimen_out: Path) -> Path:
    """The file a worker creates beside a specimen's output folder when it starts on it."""
    return specimen_out.parent / f".{specimen_out.name}{STARTED_SUFFIX}"


def _refuse_other_matches(out_dir, globs):
    """A resumed batch binds its files as the run it resumes did: else every specimen would be skipped
    and the table rewritten without its values."""
    try:
        before = json.loads((out_dir / SUMMARY_JSON).read_text()).get("match", {})
    except (OSError, ValueError, AttributeError):
        return
    if isinstance(before, dict) and before != globs:
        given = " ".join(f"--match {name}='{glob}'" for name, glob in before.items()) or "no --match"
        raise UserError(f"--resume: the batch in {out_dir} bound its files with {given}, this run with "
                        + (" ".join(f"--match {n}='{g}'" for n, g in globs.items()) or "no --match"),
                        hint=f"give the same as before ({given}) to resume it, or a new --out")


def _declared_units(static) -> dict:
    """Result names (after ``as:``) -> the unit their kernels declare, for the scalar outputs that have one."""
    units = {}
    for step in static.steps:
        for output, name in zip(step.spec.pushes, step.outputs):
            if output.unit:
                units[name] = output.unit
    return units


@contextlib.contextmanager
def _main_script_hidden_if_missing():
    """Spawned workers start by running the parent's main script again, from its path.

    A script read from standard input (``python -``) or typed into an interactive session
    names a file that does not exist (``<stdin>``), and every worker died opening it. The
    workers run only :func:`run_specimen`, none of the script: while they start, such a main
    module shows no path (a script that does exist is left alone, as multiprocessing expects).
    """
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if path is None or getattr(main, "__spec__", None) is not None or os.path.exists(path):
        yield
        return
    del main.__file__
    try:
        yield
    finally:
        main.__file__ = path


WORKER_DIED = ("its worker process died before the specimen finished (killed, out of memory, or a crash in a "
               "compiled library); rerun the batch with --resume (and the same --match), with fewer -j if memory ran out")


def _run_pool(args, to_run, tables, progress, call, out_dir):
    """Run ``to_run`` on worker processes, recording each row as it finishes.

    A worker that dies (killed, out of memory) breaks the whole local pool, which stops its
    other workers too. The specimens that had not started run again on a new pool; of those
    that had, a lone one fails with :data:`WORKER_DIED`, and several are each run again on a
    pool of their own, so that only the one that kills its worker fails.
    """
    rounds = [(list(to_run), args.jobs)]
    while rounds:
        group, jobs = rounds.pop(0)
        broken = _pool_round(args, group, jobs, tables, progress, call, out_dir)
        unfinished = [s for s in group if tables.rows[s.name]["status"] == "pending"]
        began = [s for s in unfinished if _started_marker(out_dir.resolve() / s.name).exists()]
        for specimen in to_run:
            _started_marker(out_dir.resolve() / specimen.name).unlink(missing_ok=True)
        if not broken or not unfinished:
            continue
        if len(began) > 1:
            rounds[:0] = [([specimen], 1) for specimen in began]  # which of them died is not known
        # Without a start of its own to blame (a worker that died starting up), nothing is run again.
        for specimen in (began if len(began) == 1 else [] if began else unfinished):
            row = {"specimen": specimen.name, "status": "failed", "error": WORKER_DIED, "seconds": "", "results": {}}
            tables.record(row)
            progress.update(row)
        rest = [s for s in unfinished if s not in began] if began else []
        if rest:
            rounds.append((rest, jobs))


def _pool_round(args, group, jobs, tables, progress, call, out_dir) -> bool:
    """One pool over ``group``; whether a worker died and broke it."""
    broken = False
    with _main_script_hidden_if_missing():
        submit, completed, shutdown = _submitter(args, min(jobs, len(group)))
        try:
            futures = {submit(*call(s)): s.name for s in group}
            for future in completed(list(futures)):
                try:
                    row = future.result()
                except BrokenProcessPool:
                    broken = True  # the unfinished ones all fail so: sorted out by the caller
                    continue
                except Exception as exc:  # a Dask worker lost: that specimen only
                    row = {"specimen": futures[future], "status": "failed", "seconds": "", "results": {},
                           "error": f"{WORKER_DIED} ({type(exc).__name__}: {exc})"}
                tables.record(row)
                progress.update(row)
        finally:
            shutdown()
    return broken


def _not_ratio(static) -> set:
    """Result names (after ``as:``) of the scalar outputs declared ``ratio=False`` (no CoV over specimens)."""
    names = set()
    for step in static.steps:
        for output, name in zip(step.spec.pushes, step.outputs):
            if output.unit and not output.ratio:
                names.add(name)
    return names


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
    globs = parse_matches(pipeline, args.match)
    if args.jobs < 1:
        raise UserError("-j must be at least 1")
    out_dir = Path(args.out)
    if out_dir.exists() and not out_dir.is_dir():
        raise UserError(f"--out {out_dir} exists and is a file, not a folder", hint="choose a folder path")
    specimens_dir = Path(args.specimens).resolve()
    if out_dir.resolve() == specimens_dir or specimens_dir in out_dir.resolve().parents:
        # Its results would be read as a specimen (or its files as the specimens' inputs) by the next run.
        raise UserError(f"--out {out_dir} is inside the specimens folder {args.specimens}",
                        hint="write the results to a folder outside the specimens folder")
    discover(pipeline, args.specimens, globs)  # a missing or empty specimens folder is refused before --out is made
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out_dir}: cannot create it: {exc.strerror}",
                        hint="choose a folder you can write to") from None
    with FolderLock(out_dir) as lock:
        if lock.took_over:
            time.sleep(3 * WATCHDOG_SECONDS)  # the dead batch's workers notice and exit first
        _remove_stale_staging(out_dir)
        if args.resume:
            _refuse_other_matches(out_dir, globs)
        # The results a document will hold: the listed ones, or every scalar pushed (cartpipe.executor).
        units = {name: unit for name, unit in _declared_units(static).items()
                 if pipeline.results is None or name in pipeline.results}
        return _run_locked(args, pipeline, overrides, kernel_dirs, params, out_dir, _not_ratio(static), globs, units)


def _run_locked(args, pipeline, overrides, kernel_dirs, params, out_dir, without_cov=(), globs=None, units=None):
    specimens = discover(pipeline, args.specimens, globs)
    # Said at once: checking --resume hashes every input, and workers take seconds to start.
    print(f"cartpipe batch: {pipeline.name} on {len(specimens)} specimen{'s' if len(specimens) != 1 else ''} "
          f"in {args.specimens} -> {out_dir} ({args.executor}, -j {args.jobs})", file=sys.stderr, flush=True)
    tables = BatchTables(out_dir, pipeline, specimens, long_csv=args.long_csv, without_cov=without_cov, units=units,
                         globs=globs)
    progress = Progress(len(specimens))

    to_run = []
    for specimen in specimens:
        result_file = out_dir / specimen.name / "results.json"
        if specimen.bindings is None:
            row = {"specimen": specimen.name, "status": "skipped", "error": specimen.binding_error,
                   "seconds": "", "results": {}}
        elif args.resume and is_up_to_date(result_file, pipeline, params, specimen.bindings):
            # A resumed row keeps the time its run took, so the table's seconds stay true.
            document = json.loads(result_file.read_text())
            row = {"specimen": specimen.name, "status": "ok", "error": "",
                   "seconds": document.get("seconds_total", ""), "results": document["results"],
                   "warnings": document.get("warnings", [])}
        else:
            to_run.append(specimen)
            continue
        tables.rows[specimen.name] = row
        progress.update(row)
    for row in tables.rows.values():
        for name, result in row["results"].items():
            tables.units.setdefault(name, result["unit"])
    tables.write()

    resumed = len(specimens) - len(to_run) - sum(s.bindings is None for s in specimens)
    if to_run:
        print(f"cartpipe batch: running {len(to_run)}"
              + (f", {resumed} up to date (--resume)" if resumed else "")
              + f"; starting {min(args.jobs, len(to_run))} worker{'s' if min(args.jobs, len(to_run)) > 1 else ''}",
              file=sys.stderr, flush=True)
        _run_pool(args, to_run, tables, progress,
                  lambda s: (run_specimen, str(pipeline.path.resolve()), s.name,
                             {k: str(Path(v).resolve()) for k, v in s.bindings.items()}, overrides,
                             str(out_dir.resolve() / s.name), kernel_dirs), out_dir)
    progress.close()
    failed = [r for r in tables.rows.values() if r["status"] != "ok"]
    print(f"cartpipe batch: {len(tables.rows) - len(failed)} of {len(tables.rows)} specimens ok; "
          f"table: {out_dir / RESULTS_CSV}", file=sys.stderr)
    for row in failed:
        print(f"  {row['specimen']}: {row['status']}: {row['error']}", file=sys.stderr)
    if tables.summary["results"]:
        print(summary_table(tables.summary["results"], len(tables.rows)), flush=True)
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
