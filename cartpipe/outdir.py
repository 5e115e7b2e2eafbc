"""The ``--out`` folder: all-or-nothing publishing, path confinement, stale staging, folder locks.

Protocol (README, "Output folders"). ``--out`` holds the files of exactly one run, and
``results.json`` is its commit marker: a folder is a complete run if and only if it
holds ``results.json``, and every file that document lists belongs to that run.

- ``--out`` does not exist: everything, ``results.json`` included, is staged in a hidden
  sibling ``.NAME.cartpipe-PID-*`` and the staging folder is renamed to ``--out`` (one
  atomic rename: the folder appears complete or not at all).
- ``--out`` exists: everything is staged in ``--out/.cartpipe-staging-PID-*``. Publishing
  writes a journal into the staging folder (the commit point), removes the earlier run's
  ``results.json`` and the files it listed, moves the new files in and ``results.json``
  last. A kill before the journal leaves the folder untouched; a kill after it leaves a
  folder without ``results.json`` (visibly incomplete) that the next start rolls forward.
  Files in ``--out`` that no run listed are left alone.

Staging folders carry the pid of their run; a start removes (or rolls forward) those whose
process is gone. Every saved path is checked lexically before anything runs (relative,
no ``..``, no NUL, names of at most 255 bytes) and resolved against the real ``--out``
(symlinks followed) before and while publishing.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path, PurePosixPath, PureWindowsPath

from cartpipe.errors import UserError

RESULT_FILE = "results.json"
STAGING_PREFIX = ".cartpipe-staging-"
JOURNAL = ".cartpipe-commit.json"
PUBLISH_LOCK = ".cartpipe-publish.lock"
MAX_NAME_BYTES = 255
_INSIDE_STAGING = re.compile(r"^\.cartpipe-staging-(\d+)-")
_LOCK_FILE = re.compile(r"^\.cartpipe[-.a-z]*\.lock(?:\.(\d+))?$")
_SIBLING_STAGING = re.compile(r"^\..+\.cartpipe-(\d+)-[^.]*$")
OUTPUT_HINT = "write a relative file path such as `path: closed.ply` or `path: maps/thickness.ply`"


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this machine (a zombie counts as gone)."""
    if pid <= 0:
        return False
    if pid == os.getpid():
        return True
    if sys.platform == "win32":
        import ctypes

        handle = ctypes.windll.kernel32.OpenProcess(0x1000, False, pid)  # PROCESS_QUERY_LIMITED_INFORMATION
        if not handle:
            return False
        code = ctypes.c_ulong()
        ctypes.windll.kernel32.GetExitCodeProcess(handle, ctypes.byref(code))
        ctypes.windll.kernel32.CloseHandle(handle)
        return code.value == 259  # STILL_ACTIVE
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    with contextlib.suppress(OSError):
        with open(f"/proc/{pid}/stat") as handle:
            if handle.read().rsplit(")", 1)[-1].split()[0] == "Z":
                return False
    return True


def check_output_path(relative) -> str:
    """Refuse a ``save`` path that could leave ``--out`` or is not a file name; return it as text.

    Examples
    --------
    >>> check_output_path("maps/closed.ply")
    'maps/closed.ply'
    >>> check_output_path("../closed.ply")
    Traceback (most recent call last):
    ...
    cartpipe.errors.UserError: output path '../closed.ply' must be relative to --out, without '..' (write a relative file path such as `path: closed.ply` or `path: maps/thickness.ply`)
    """
    text = str(relative)
    if "\x00" in text:
        raise UserError(f"output path {text!r} contains a NUL byte", hint=OUTPUT_HINT)
    posix, windows = PurePosixPath(text), PureWindowsPath(text)
    if posix.is_absolute() or windows.is_absolute() or windows.drive or text.startswith(("/", "\\")):
        raise UserError(f"output path {text!r} is absolute; it must be relative to --out", hint=OUTPUT_HINT)
    parts = [p for p in re.split(r"[\\/]", text) if p not in ("", ".")]
    if ".." in parts:
        raise UserError(f"output path {text!r} must be relative to --out, without '..'", hint=OUTPUT_HINT)
    if not parts or text.endswith(("/", "\\")):
        raise UserError(f"output path {text!r} names a folder, not a file", hint=OUTPUT_HINT)
    for part in parts:
        if len(part.encode("utf-8", "surrogateescape")) > MAX_NAME_BYTES:
            raise UserError(f"output path {text[:40]!r}...: a name is longer than {MAX_NAME_BYTES} bytes",
                            hint="use a shorter file name")
    if parts == [RESULT_FILE] or parts[0].startswith((STAGING_PREFIX, JOURNAL)):
        raise UserError(f"output path {text!r} is reserved for cartpipe's own files", hint=OUTPUT_HINT)
    return "/".join(parts)


def confined(root: Path, relative: str) -> Path:
    """``root / relative`` after following symlinks; refused unless it stays inside ``root`` (resolved)."""
    root = Path(root).resolve()
    target = (root / relative).resolve()
    if target == root or root not in target.parents:
        raise UserError(f"output path {relative!r} leads outside --out (through a symlink) to {target}",
                        hint="remove the symlink from --out or choose another path")
    return target


def _user_error(out_dir, action, exc):
    return UserError(f"--out {out_dir}: cannot {action}: {exc.strerror or exc}",
                     hint="choose a folder you can write to (it is created if missing)")


def recover_stale(folder: Path):
    """Remove uncommitted staging folders of dead runs in ``folder``; finish committed ones."""
    try:
        children = list(folder.iterdir())
    except OSError:
        return
    for child in children:
        lock = _LOCK_FILE.match(child.name)
        if lock and not pid_alive(int(lock.group(1) or FolderLock(folder, child.name).owner() or 0)):
            with contextlib.suppress(OSError):
                os.unlink(child)  # a lock, or the pid file behind one, of a process that is gone
            continue
        inside = _INSIDE_STAGING.match(child.name)
        sibling = _SIBLING_STAGING.match(child.name)
        match = inside or sibling
        if match is None or not child.is_dir() or child.is_symlink() or pid_alive(int(match.group(1))):
            continue
        if inside and (child / JOURNAL).is_file():
            with contextlib.suppress(OSError, ValueError, KeyError, UserError):
                journal = json.loads((child / JOURNAL).read_text())
                with FolderLock(folder, PUBLISH_LOCK, wait_seconds=600, what="run"):
                    _roll_forward(child, folder, journal)
        shutil.rmtree(child, ignore_errors=True)


def _roll_forward(staging: Path, out_dir: Path, journal: dict):
    """Finish a committed publish (idempotent: safe to repeat after a kill at any point)."""
    if (staging / RESULT_FILE).is_file():
        with contextlib.suppress(FileNotFoundError):
            os.unlink(out_dir / RESULT_FILE)  # from here on the folder reads as incomplete
        for relative in journal["remove"]:
            parent = (out_dir / relative).parent.resolve()
            target = parent / Path(relative).name
            if (parent == out_dir.resolve() or out_dir.resolve() in parent.parents) and not target.is_dir():
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(target)
        for relative in journal["move"]:
            source = staging / relative
            if relative != RESULT_FILE and source.is_file():
                target = confined(out_dir, relative)
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(source, target)
        os.replace(staging / RESULT_FILE, out_dir / RESULT_FILE)
    shutil.rmtree(staging, ignore_errors=True)


def previous_run_files(out_dir: Path) -> list:
    """The files the run in ``out_dir`` wrote (its results.json and the saved files it lists)."""
    result = out_dir / RESULT_FILE
    if not result.is_file():
        return []
    files = [RESULT_FILE]
    with contextlib.suppress(OSError, ValueError, TypeError, AttributeError):
        document = json.loads(result.read_text())
        for step in document.get("steps", []):
            for saved in step.get("saved", []):
                with contextlib.suppress(UserError):
                    files.append(check_output_path(saved))
    return files


class OutputFolder:
    """Staging and publishing for one run's ``--out`` (see the module docstring).

    Parameters
    ----------
    out_dir : str or Path
        The user's ``--out``.
    """

    def __init__(self, out_dir):
        self.out_dir = Path(out_dir)
        self.staging = None
        self.inside = None
        self.committed = False

    def prepare(self):
        """Check ``--out``, clean up after dead runs and create the staging folder (before computing)."""
        out = self.out_dir
        if "\x00" in str(out):
            raise UserError("--out contains a NUL byte")
        try:
            exists = out.exists()
        except OSError as exc:  # a symlink loop, a name too long
            raise _user_error(out, "use it", exc) from None
        if os.path.lexists(out) and not exists:
            raise UserError(f"--out {out} is a broken symlink", hint="remove it or choose another folder")
        if exists and not out.is_dir():
            raise UserError(f"--out {out} exists and is a file, not a folder",
                            hint="choose a folder path (it is created if missing)")
        self.inside = exists
        if exists:
            real = out.resolve()
            recover_stale(real)
            recover_stale(real.parent)  # a sibling staging folder from when --out did not exist yet
            where = real
            prefix = f"{STAGING_PREFIX}{os.getpid()}-"
        else:
            where = out.absolute().parent
            while not where.exists():
                where = where.parent
            if not where.is_dir():
                raise UserError(f"--out {out}: {where} is a file, not a folder", hint="choose another --out")
            where = where.resolve()
            recover_stale(where)
            prefix = f".{out.name}.cartpipe-{os.getpid()}-"
        try:
            self.staging = Path(tempfile.mkdtemp(prefix=prefix, dir=where))
        except OSError as exc:
            raise _user_error(out, "write into " + str(where), exc) from None

    def check_paths(self, relatives):
        """Refuse planned output paths that leave ``--out`` (lexically, or through an existing symlink)."""
        for relative in relatives:
            relative = check_output_path(relative)
            if self.out_dir.is_dir():
                confined(self.out_dir, relative)

    def publish(self, document: dict):
        """Write ``results.json`` into staging, then make the whole run visible at once."""
        try:
            self._publish(document)
        except OSError as exc:  # a full disk, a folder made read-only meanwhile
            raise _user_error(self.out_dir, "publish the results", exc) from None

    def _publish(self, document):
        text = json.dumps(document, indent=2) + "\n"
        (self.staging / RESULT_FILE).write_text(text, encoding="utf-8")
        _share(self.staging / RESULT_FILE)
        staged = sorted(p.relative_to(self.staging).as_posix() for p in self.staging.rglob("*")
                        if p.is_file() or p.is_symlink())
        if not self.inside:
            self.staging.chmod(0o777 & ~_umask())
            self.out_dir.absolute().parent.mkdir(parents=True, exist_ok=True)
            try:
                os.rename(self.staging, self.out_dir)
            except OSError as exc:
                raise _user_error(self.out_dir, "create it (did another run create it meanwhile?)", exc) from None
            self.staging = None
            return
        real = self.out_dir.resolve()
        for relative in staged:
            confined(real, relative)
        # Two runs publishing into one folder at once would interleave their files.
        with FolderLock(real, PUBLISH_LOCK, wait_seconds=600, what="run"):
            journal = {"remove": sorted(set(previous_run_files(real)) - set(staged)), "move": staged}
            temporary = self.staging / (JOURNAL + ".part")
            temporary.write_text(json.dumps(journal))
            os.replace(temporary, self.staging / JOURNAL)  # the commit point
            self.committed = True  # from here on the staging folder is kept until rolled forward
            _roll_forward(self.staging, real, journal)
        self.staging = None

    def discard(self):
        """Remove the staging folder of a run that did not publish (a committed one is finished later)."""
        if self.staging is not None and not self.committed:
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging = None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _share(path: Path):
    with contextlib.suppress(OSError):
        path.chmod(0o666 & ~_umask())


class FolderLock:
    """An exclusive lock on a folder for one process: ``FOLDER/.cartpipe.lock`` holding its pid.

    A lock whose process is gone is taken over. Used by ``cartpipe batch`` so that a
    second batch (or a ``--resume``) cannot write into a folder a running batch owns.
    """

    NAME = ".cartpipe.lock"

    def __init__(self, folder, name=NAME, wait_seconds=0.0, what="batch"):
        self.path = Path(folder) / name
        self.what = what
        self.held = False
        self.took_over = False
        self.wait_seconds = wait_seconds

    def acquire(self):
        # The pid is written to a private file first and linked into place, so the lock
        # never exists without its owner (a reader could take an empty one for stale).
        mine = self.path.with_name(f"{self.NAME}.{os.getpid()}")
        try:
            mine.write_text(f"{os.getpid()}\n")
        except OSError as exc:
            raise _user_error(self.path.parent, "create a lock file", exc) from None
        try:
            return self._link(mine)
        finally:
            with contextlib.suppress(OSError):
                os.unlink(mine)

    def _link(self, mine):
        import time

        deadline = time.monotonic() + self.wait_seconds
        for _ in range(3):
            try:
                os.link(mine, self.path)
            except FileExistsError:
                owner = self.owner()
                while owner is not None and pid_alive(owner) and time.monotonic() < deadline:
                    time.sleep(0.05)
                    owner = self.owner()
                if owner is not None and pid_alive(owner):
                    raise UserError(f"{self.path.parent}: another cartpipe {self.what} (pid {owner}) is writing here",
                                    hint=f"wait for it to finish, or stop it (kill {owner}) and rerun with "
                                         "--resume") from None
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(self.path)  # the owner died without cleaning up
                self.took_over = True
                continue
            except OSError as exc:
                raise _user_error(self.path.parent, "create a lock file", exc) from None
            self.held = True
            return self
        raise UserError(f"{self.path.parent}: cannot take the folder lock {self.path}",
                        hint="another batch is starting in the same folder; run one at a time")

    def owner(self):
        try:
            return int(self.path.read_text().split()[0])
        except (OSError, ValueError, IndexError):
            return None

    def release(self):
        if self.held and self.owner() == os.getpid():
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)
        self.held = False

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False
