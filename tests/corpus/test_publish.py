"""Issue 19: the --out folder is all-or-nothing, confined, cleaned up after dead runs; batches die with
their parent and lock their folder.

The fault-injection tests kill ``run`` with SIGKILL just before each file-system change it makes
(every mkdir, write, rename and unlink, counted in a forked child) and at random moments of a
``batch``, and check that every ``--out`` is then either untouched or a complete run.
"""

from __future__ import annotations

import builtins
import contextlib
import io
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import trimesh

from cartpipe.apps.cli import main
from cartpipe.outdir import JOURNAL, RESULT_FILE, STAGING_PREFIX, FolderLock, recover_stale
from tests.conftest import REPO

POSIX = pytest.mark.skipif(not hasattr(os, "fork"), reason="fork and SIGKILL are POSIX")

SAVING = """\
name: saving
inputs:
  cartilage: {glob: "*cart*"}
steps:
  - load: {path: "${cartilage}"}
  - save: {path: closed.ply}
  - save: {path: %s}
  - volume
results: [volume]
"""


def cli(*args):
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        rc = main([str(a) for a in args])
    assert "Traceback" not in stderr.getvalue()
    return rc, stdout.getvalue(), stderr.getvalue()


@pytest.fixture
def work(tmp_path):
    """Two closed spheres of different sizes and two pipelines saving different second files."""
    trimesh.creation.icosphere(2, radius=10).export(tmp_path / "small_cart.ply")
    trimesh.creation.icosphere(3, radius=12).export(tmp_path / "large_cart.ply")
    (tmp_path / "old.yaml").write_text(SAVING % "maps/old_only.ply")
    (tmp_path / "new.yaml").write_text(SAVING % "new_only.ply")
    return tmp_path


def visible(out: Path) -> dict:
    """Relative path -> bytes of every file a reader sees (cartpipe's hidden staging excluded)."""
    if not out.exists():
        return {}
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and not any(part.startswith(".cartpipe") for part in p.relative_to(out).parts)}


def hidden_leftovers(out: Path) -> list:
    parent = [p.name for p in out.parent.glob(f".{out.name}.cartpipe-*")]
    inside = [p.name for p in out.glob(f"{STAGING_PREFIX}*")] if out.is_dir() else []
    return parent + inside


def test_a_rerun_replaces_the_earlier_run_and_keeps_foreign_files(work):
    out = work / "out"
    assert cli("run", work / "old.yaml", work / "small_cart.ply", "--out", out, "--quiet")[0] == 0
    assert set(visible(out)) == {"closed.ply", "maps/old_only.ply", RESULT_FILE}
    (out / "notes.txt").write_text("my notes")
    assert cli("run", work / "new.yaml", work / "large_cart.ply", "--out", out, "--quiet")[0] == 0
    assert set(visible(out)) == {"closed.ply", "new_only.ply", RESULT_FILE, "notes.txt"}
    document = json.loads((out / RESULT_FILE).read_text())
    assert document["inputs"]["cartilage"]["path"].endswith("large_cart.ply")
    assert len(trimesh.load(out / "closed.ply").faces) == document["steps"][0]["report"]["faces"]
    assert hidden_leftovers(out) == []


def test_a_failing_run_leaves_an_earlier_run_untouched(work):
    out = work / "out"
    assert cli("run", work / "old.yaml", work / "small_cart.ply", "--out", out, "--quiet")[0] == 0
    before = visible(out)
    open_patch = work / "open_cart.ply"
    trimesh.Trimesh([[0, 0, 0], [10, 0, 0], [0, 10, 0], [10, 10, 1], [5, 5, 3]],
                    [[0, 1, 2], [1, 3, 2], [0, 4, 1], [1, 4, 3]]).export(open_patch)
    rc, stdout, stderr = cli("run", work / "new.yaml", open_patch, "--out", out, "--quiet")
    assert rc == 2 and "step 4 (volume)" in stderr, stderr
    assert visible(out) == before and hidden_leftovers(out) == []


@pytest.mark.parametrize("case", ["file", "under_a_file"])
def test_a_bad_out_is_refused_before_computing(work, case):
    (work / "afile").write_text("x")
    out = work / "afile" if case == "file" else work / "afile" / "sub"
    rc, stdout, stderr = cli("run", work / "new.yaml", work / "small_cart.ply", "--out", out)
    assert rc == 2 and "is a file, not a folder" in stderr, stderr
    assert "[1/" not in stderr, "refused only after computing"
    assert (work / "afile").read_text() == "x"


def test_a_symlink_in_out_cannot_lead_a_save_outside(work):
    out, elsewhere = work / "out", work / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    (out / "maps").symlink_to(elsewhere)
    rc, stdout, stderr = cli("run", work / "old.yaml", work / "small_cart.ply", "--out", out)
    assert rc == 2, stderr
    assert "old.yaml:7: step 3 (save): output path 'maps/old_only.ply' leads outside --out" in stderr
    assert "[1/" not in stderr
    assert list(elsewhere.iterdir()) == [] and visible(out) == {}


@pytest.mark.parametrize("path, words", [
    ("../x.ply", "without '..'"), ("/tmp/x.ply", "is absolute"), ("'a\\0b.ply'", "NUL byte"),
    ("'" + "a" * 256 + ".ply'", "longer than 255 bytes"), ("'.'", "names a folder"), ("maps/", "names a folder"),
    ("results.json", "reserved"), ("C:/x.ply", "is absolute"),
])
def test_validate_refuses_output_paths_that_leave_out(work, path, words):
    pipeline = work / "bad.yaml"
    pipeline.write_text(SAVING % (path.replace("'", '"') if path.startswith("'") else path))
    rc, stdout, stderr = cli("validate", pipeline)
    assert rc == 2 and "bad.yaml:7: step 3 (save): parameter path" in stderr and words in stderr, stderr


def test_stale_staging_of_dead_runs_is_removed_and_a_live_one_kept(work):
    out = work / "out"
    dead = _dead_pid()
    out.mkdir()
    (out / f"{STAGING_PREFIX}{dead}-abc").mkdir()
    (out / f"{STAGING_PREFIX}{dead}-abc" / "closed.ply").write_text("half")
    (out / f"{STAGING_PREFIX}{os.getppid()}-live").mkdir()
    (work / f".other.cartpipe-{dead}-xyz").mkdir()
    assert cli("run", work / "new.yaml", work / "small_cart.ply", "--out", out, "--quiet")[0] == 0
    assert sorted(p.name for p in out.glob(".cartpipe-staging-*")) == [f"{STAGING_PREFIX}{os.getppid()}-live"]
    assert not (work / f".other.cartpipe-{dead}-xyz").exists()
    assert set(visible(out)) == {"closed.ply", "new_only.ply", RESULT_FILE}


def _dead_pid():
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


# ---------------------------------------------------------------- fault injection: run

MUTATIONS = ("replace", "rename", "unlink", "rmdir", "mkdir", "link")


def _run_killed_at(n, args):
    """Fork; the child runs ``cartpipe run`` and SIGKILLs itself just before its n-th file-system change."""
    pid = os.fork()
    if pid:
        _, status = os.waitpid(pid, 0)
        return os.WIFSIGNALED(status)
    try:
        count = [0]

        def before_change():
            count[0] += 1
            if count[0] == n:
                os.kill(os.getpid(), signal.SIGKILL)

        def wrap(function):
            def wrapped(*a, **k):
                before_change()
                return function(*a, **k)
            return wrapped

        for name in MUTATIONS:
            setattr(os, name, wrap(getattr(os, name)))
        real_open = builtins.open

        def counting_open(file, mode="r", *a, **k):
            if any(c in mode for c in "wax+"):
                before_change()
            return real_open(file, mode, *a, **k)

        builtins.open = counting_open
        io.open = counting_open
        sys.stdout = sys.stderr = open(os.devnull, "w")
        main([str(a) for a in args])
    finally:
        os._exit(0)


@POSIX
@pytest.mark.parametrize("earlier_run", [False, True])
def test_sigkill_at_every_file_system_change_leaves_out_untouched_or_complete(work, earlier_run):
    old_out, reference = work / "old_ref", work / "new_ref"
    assert cli("run", work / "old.yaml", work / "small_cart.ply", "--out", old_out, "--quiet")[0] == 0
    assert cli("run", work / "new.yaml", work / "large_cart.ply", "--out", reference, "--quiet")[0] == 0
    new = _comparable(visible(reference))
    kills = 0
    for n in range(1, 200):
        out = work / f"out{n}"
        if earlier_run:
            assert cli("run", work / "old.yaml", work / "small_cart.ply", "--out", out, "--quiet")[0] == 0
        before = visible(out)
        killed = _run_killed_at(n, ["run", work / "new.yaml", work / "large_cart.ply", "--out", out, "--quiet"])
        after = visible(out)
        if not killed:
            assert _comparable(after) == new
            break
        kills += 1
        committed = [p for p in out.glob(f"{STAGING_PREFIX}*/{JOURNAL}")] if out.is_dir() else []
        if committed:  # killed while publishing: the old run, visibly incomplete (no results.json), or the new run
            assert after == before or RESULT_FILE not in after or _comparable(after) == new, n
            recover_stale(out)
            after = visible(out)
        assert after == before or _comparable(after) == new, f"killed before change {n}: {sorted(after)}"
        assert RESULT_FILE not in after or _comparable(after) == new or after == before
        # the next start cleans up whatever the killed run left
        recover_stale(out.parent)
        if out.is_dir():
            recover_stale(out)
        assert hidden_leftovers(out) == [], n
    assert kills >= (8 if earlier_run else 4), kills


def _comparable(files: dict) -> dict:
    """Files with results.json reduced to what does not change between two identical runs."""
    files = dict(files)
    if RESULT_FILE in files:
        document = json.loads(files[RESULT_FILE])
        files[RESULT_FILE] = json.dumps({"results": document["results"], "inputs": document["inputs"],
                                         "saved": [s["saved"] for s in document["steps"]]})
    return files


# ---------------------------------------------------------------- batch: kills, orphans, lock

def _children(pid):
    """Pids whose parent is ``pid`` (Linux /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            with contextlib.suppress(OSError, IndexError):
                if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    found.append(int(entry.name))
    return found


def _alive(pid):
    from cartpipe.outdir import pid_alive

    return pid_alive(pid)


@pytest.fixture(scope="module")
def shells(tmp_path_factory):
    from cartpipe.apps.synth import SpecimenParams, generate_specimen

    root = tmp_path_factory.mktemp("shells")
    for k in range(4):
        generate_specimen(SpecimenParams.create("sphere-shell", faces=1200, seed=k), root / f"s{k}")
    return root


SLOW_BATCH = """\
name: slow
inputs:
  cartilage: {glob: "cartilage.ply"}
steps:
  - load: {path: "${cartilage}"}
  - nap: {sleep_s: %s}
  - save: {path: saved.ply}
  - area
results: [area]
"""
NAP_KERNEL = '''
import time
from cartpipe import Input, Param, kernel

@kernel("nap", pops=[Input("mesh", keep=True)],
        params=[Param("sleep_s", float, 0.0, description="pause", unit="s", min=0)])
def nap(ctx, mesh, *, sleep_s):
    """Sleep (test helper: a specimen that takes a while)."""
    time.sleep(sleep_s)
'''


def slow_batch(tmp_path, sleep_s):
    (tmp_path / "k").mkdir(exist_ok=True)
    (tmp_path / "k" / "nap.py").write_text(NAP_KERNEL)
    pipeline = tmp_path / "slow.yaml"
    pipeline.write_text(SLOW_BATCH % sleep_s)
    return pipeline, ["--kernels", tmp_path / "k"]


def batch(*args):
    return subprocess.run([sys.executable, "-m", "cartpipe", "batch", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads worker pids from /proc (Linux)")
def test_killing_the_batch_parent_kills_its_workers_and_leaves_whole_specimens(tmp_path, shells):
    pipeline, kernels = slow_batch(tmp_path, 1.5)
    out = tmp_path / "out"
    process = subprocess.Popen([sys.executable, "-m", "cartpipe", "batch", *map(str, [pipeline, shells, "--out", out,
                                "-j", "2", *kernels])], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    workers = []
    while time.monotonic() < deadline and len(workers) < 2:
        workers = [p for p in _children(process.pid) if "spawn" in Path(f"/proc/{p}/cmdline").read_text()]
        time.sleep(0.05)
    assert len(workers) == 2, "the pool never started"
    time.sleep(random.uniform(0.0, 3.0))
    process.kill()  # the parent only, as a user's `kill -9 PID` does
    process.wait()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    orphans = [w for w in workers if _alive(w)]
    for orphan in orphans:  # do not leave them running when the test fails
        os.kill(orphan, signal.SIGKILL)
    assert not orphans, "orphan workers outlived their batch"
    for specimen in out.glob("s[0-9]"):  # each specimen folder is a complete run (no half-published one)
        assert {p.name for p in specimen.iterdir()} == {"saved.ply", RESULT_FILE}, sorted(specimen.iterdir())
    finished = len(list(out.glob("s[0-9]")))
    assert finished < 4, "the kill must land before the batch ends"
    resumed = batch(pipeline, shells, "--out", out, "-j", "2", "--resume", *kernels)
    assert resumed.returncode == 0, resumed.stderr
    assert sorted(p.name for p in out.glob("s[0-9]")) == ["s0", "s1", "s2", "s3"]
    assert not list(out.glob(".*cartpipe-*")) and not (out / FolderLock.NAME).exists()


def test_a_second_batch_is_refused_while_one_holds_the_folder(tmp_path, shells):
    pipeline, kernels = slow_batch(tmp_path, 0)
    out = tmp_path / "out"
    out.mkdir()
    (out / FolderLock.NAME).write_text(f"{os.getpid()}\n")  # this test process plays the running batch
    refused = batch(pipeline, shells, "--out", out, "--resume", "-j", "1", *kernels)
    assert refused.returncode == 2, refused.stderr
    assert f"another cartpipe batch (pid {os.getpid()}) is writing here" in refused.stderr
    assert not list(out.glob("s[0-9]"))
    (out / FolderLock.NAME).write_text(f"{_dead_pid()}\n")  # its owner died: the lock is taken over
    taken_over = batch(pipeline, shells, "--out", out, "--resume", "-j", "1", *kernels)
    assert taken_over.returncode == 0, taken_over.stderr
    assert not (out / FolderLock.NAME).exists()


def test_two_runs_publishing_into_one_folder_at_once_leave_one_consistent_run(work):
    out = work / "out"
    out.mkdir()
    for _ in range(3):
        runs = [subprocess.Popen([sys.executable, "-m", "cartpipe", "run", str(work / "new.yaml"), str(work / mesh),
                                  "--out", str(out), "--quiet"], cwd=REPO, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE, text=True) for mesh in ("small_cart.ply", "large_cart.ply")]
        for process in runs:
            assert process.wait(timeout=300) == 0, process.stderr.read()
        document = json.loads((out / RESULT_FILE).read_text())
        assert len(trimesh.load(out / "closed.ply").faces) == document["steps"][0]["report"]["faces"]
        assert set(visible(out)) == {"closed.ply", "new_only.ply", RESULT_FILE}
        assert hidden_leftovers(out) == [] and not list(out.glob(".cartpipe*lock*"))


@pytest.mark.parametrize("where", ["save", "publish"])
def test_a_full_disk_is_an_exit_2_message_and_publishes_nothing(work, monkeypatch, where):
    import errno

    import cartpipe.kernels.io
    import cartpipe.outdir

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "closed.ply")

    out = work / "out"
    assert cli("run", work / "old.yaml", work / "small_cart.ply", "--out", out, "--quiet")[0] == 0
    before = visible(out)
    if where == "save":
        monkeypatch.setattr(cartpipe.kernels.io, "write_mesh", full)
    else:
        monkeypatch.setattr(cartpipe.outdir.OutputFolder, "_publish", full)
    rc, stdout, stderr = cli("run", work / "new.yaml", work / "large_cart.ply", "--out", out, "--quiet")
    assert rc == 2 and os.strerror(errno.ENOSPC) in stderr, stderr
    assert ("new.yaml:6: step 2 (save): cannot write closed.ply" if where == "save"
            else "cannot publish the results") in stderr
    assert visible(out) == before and hidden_leftovers(out) == []


def test_a_save_path_that_is_an_input_file_is_refused(work):
    (work / "inplace.yaml").write_text(SAVING % "small_cart.ply")
    before = (work / "small_cart.ply").read_bytes()
    rc, stdout, stderr = cli("run", work / "inplace.yaml", work / "small_cart.ply", "--out", work)
    assert rc == 2 and "output path 'small_cart.ply' is the input file of cartilage" in stderr, stderr
    assert (work / "small_cart.ply").read_bytes() == before and not (work / RESULT_FILE).exists()
