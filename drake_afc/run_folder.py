"""Output folders a run or a sweep writes, and the one rule that protects what they replace: only a verified
earlier output of the same kind (a folder whose ``complete.json`` lists exactly the files it holds, each with its
recorded size and SHA-256) is ever removed or replaced; anything else is refused with :class:`OutputError`.

A run folder is written atomically (:func:`run_folder`): into a hidden partial folder beside it, completed by
the marker ``complete.json`` (written last) and renamed into place, replacing an earlier run folder whole. A lock
beside the folder refuses a second run into it, and a run into a folder inside or around another run's.
docs/reliability.md describes the rules. Standard library only: the CLI uses :func:`signals_deferred` before it
imports anything heavy.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import glob
import hashlib
import json
import os
import re
import shutil
import signal
import threading
from pathlib import Path

COMPLETE_MARKER = "complete.json"
# Written into a partial folder when it is made (and removed just before it is renamed into place): what tells a
# partial folder of a killed run from a user's folder of a similar name.
PARTIAL_OWNER = ".drake-afc-partial"
# What an output folder of each kind may hold (name -> what it is): anything else is someone else's, and the
# folder is refused rather than replaced. "figures" holds PNGs only, "cases" one run folder per case.
RUN_ENTRIES = {"metrics.json": "file", "timeseries.npz": "file", "scenario.yaml": "file", "replay.html": "file",
               "diagram.svg": "file", "diagram.dot": "file", "figures": "figures", "case.json": "file",
               "error.txt": "file", COMPLETE_MARKER: "file"}
SWEEP_ENTRIES = {"results.csv": "file", "cases": "cases", "figures": "figures", COMPLETE_MARKER: "file"}
# The partial folder's and the lock's names add up to 25 bytes to the folder's name (NAME_MAX is 255).
MAX_FOLDER_NAME_BYTES = 200


class OutputError(ValueError):
    """An output folder that cannot be used (bad input: the CLI exits with 2); the message names it."""


# ---------------------------------------------------------------------------------------------------------
# Signals


@contextlib.contextmanager
def signals_deferred(committed: Path | None = None):
    """SIGINT and SIGTERM received inside the block take effect when it ends (their handlers then run, in the
    order received), so that what the block writes or renames is whole. When the block ended normally, the
    KeyboardInterrupt a handler raises then carries ``committed`` as its attribute ``committed`` (the folder the
    block put in place: the work was done before the stop). Only in the main thread, where Python runs its signal
    handlers; elsewhere (a sweep's worker thread) the block runs as is. (Masking the signals in the main thread
    would not do: the kernel then hands them to another thread, e.g. Meshcat's, and Python still raises the
    KeyboardInterrupt in the main thread at once.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received = []
    previous = {signum: signal.signal(signum, lambda signum, frame: received.append(signum))
                for signum in (signal.SIGINT, signal.SIGTERM)}
    finished = False
    try:
        yield
        finished = True
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum in received:
            try:
                signal.raise_signal(signum)
            except KeyboardInterrupt as stop:
                if finished and committed is not None:
                    stop.committed = committed
                raise


# ---------------------------------------------------------------------------------------------------------
# Completion markers


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _listed_files(folder: Path, kind: str) -> list[Path]:
    """The files a ``kind`` folder's marker lists: every file below it but the marker and the partial folder's
    owner file; a sweep's cases (each has its own marker) are not listed."""
    skipped = {COMPLETE_MARKER, PARTIAL_OWNER} | ({"cases"} if kind == "sweep" else set())
    return [p for p in sorted(folder.rglob("*"))
            if p.is_file() and p.relative_to(folder).parts[0] not in skipped]


def write_marker(folder: Path, status: str, kind: str = "run") -> Path:
    """Writes ``folder``/complete.json, the completion marker, after everything else: the ``kind`` ("run" or
    "sweep"), ``status`` ("ok" or "failed") and the size (bytes) and SHA-256 of every file in the folder."""
    files = {p.relative_to(folder).as_posix(): {"bytes": p.stat().st_size, "sha256": _sha256(p)}
             for p in _listed_files(folder, kind)}
    path = folder / COMPLETE_MARKER
    path.write_text(json.dumps({"kind": kind, "status": status, "files": files}, indent=2) + "\n")
    return path


def verified_marker(folder: Path) -> dict | None:
    """``folder``'s completion marker (kind, status, files) when every file it lists has its recorded size and
    SHA-256; None for a folder without one (interrupted, or not written by drake-afc) or with a damaged file."""
    try:
        marker = json.loads((Path(folder) / COMPLETE_MARKER).read_text())
        for name, expected in marker["files"].items():
            path = Path(folder) / name
            if path.is_symlink() or path.stat().st_size != expected["bytes"] or _sha256(path) != expected["sha256"]:
                return None
        marker.setdefault("kind", "run")
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    return marker


# ---------------------------------------------------------------------------------------------------------
# Checks


def _is_expected(entry: Path, what: str | None) -> bool:
    """Whether ``entry`` is ``what`` (a RUN_ENTRIES or SWEEP_ENTRIES value; None: a name neither has)."""
    if what is None or entry.is_symlink():
        return False
    if what == "file":
        return entry.is_file()
    if not entry.is_dir():
        return False
    if what == "figures":
        return all(p.suffix == ".png" and p.is_file() and not p.is_symlink() for p in entry.iterdir())
    # "cases": case folders (each checked when its case runs), and the hidden locks and partial folders beside them
    return all(p.is_dir() or p.name.startswith(".") for p in entry.iterdir())


def refusal(folder: Path, kind: str) -> str | None:
    """Why the existing folder ``folder`` is not a ``kind`` ("run" or "sweep") folder drake-afc may replace or
    write into (a phrase to follow its name), or None when it may: it is empty, or it holds only what a ``kind``
    folder holds and its complete.json verifies and lists every file (for a sweep: every file outside its cases,
    which are checked one by one when they run; a sweep interrupted before its first table holds cases only)."""
    entries = list(folder.iterdir())
    allowed = RUN_ENTRIES if kind == "run" else SWEEP_ENTRIES
    foreign = sorted(e.name for e in entries if not _is_expected(e, allowed.get(e.name)))
    if foreign:
        return (f"holds files that are not a drake-afc {kind}'s ({', '.join(foreign[:5])}"
                f"{', ...' if len(foreign) > 5 else ''})")
    listed = {p.relative_to(folder).as_posix() for p in _listed_files(folder, kind)}
    if not listed:
        return None  # empty, or a sweep's cases only
    marker = verified_marker(folder)
    if marker is None:
        return ("holds files but no complete.json that verifies them (not a finished drake-afc "
                f"{kind}, or changed since)")
    if marker["kind"] != kind:
        return f"is a drake-afc {marker['kind']} folder, not a {kind}'s"
    unlisted = sorted(listed - set(marker["files"]))
    if unlisted:
        return f"holds files its complete.json does not list ({', '.join(unlisted[:5])})"
    return None


def check_out_dir(out_dir, kind: str = "run", inputs=()) -> Path:
    """``out_dir`` as an absolute path, if a ``kind`` ("run" or "sweep") may write there; else raises OutputError:
    for an empty path, the current directory or a folder above it, a folder holding one of ``inputs`` (the files
    the run reads), a file or a path under one, a name longer than MAX_FOLDER_NAME_BYTES, or an existing folder
    drake-afc may not replace (:func:`refusal`)."""
    text = os.fspath(out_dir)
    if not text.strip():
        raise OutputError("--out must name a folder, got an empty path")
    out = Path(text).resolve()
    if Path.cwd().resolve().is_relative_to(out):
        raise OutputError(f"--out {text} is the current directory or holds it (its contents would be replaced)")
    for source in inputs:
        if Path(source).resolve().is_relative_to(out):
            raise OutputError(f"--out {text} holds the input {source} (its contents would be replaced)")
    if len(out.name.encode()) > MAX_FOLDER_NAME_BYTES:
        raise OutputError(f"--out {text[:200]}: the folder name must be at most {MAX_FOLDER_NAME_BYTES} bytes, got "
                          f"{len(out.name.encode())}")
    above = next(p for p in out.parents if p.exists())
    if not above.is_dir():
        raise OutputError(f"--out {text}: {above} is a file, not a folder")
    if out.exists():
        if not out.is_dir():
            raise OutputError(f"--out {text} is a file, not a folder")
        reason = refusal(out, kind)
        if reason is not None:
            raise OutputError(f"--out {text} {reason}: choose another folder")
    return out


def _lock_path(folder: Path) -> Path:
    return folder.parent / f".{folder.name}.lock"


def _held(lock: Path) -> bool:
    """Whether another open file description holds the flock of ``lock`` (a run's lock file)."""
    try:
        descriptor = os.open(lock, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return False
    try:
        fcntl.flock(descriptor, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(descriptor)


def check_no_nested_run(out: Path, within: Path | None = None) -> None:
    """Raises OutputError when ``out`` lies inside a folder another drake-afc run holds (its lock is held), or
    holds one: either run's commit would replace the other's folder. ``within``: the sweep folder whose lock the
    caller's own sweep holds (a case's folder lies inside it); it and the folders above it are not looked at."""
    for folder in out.parents:
        if within is not None and within.is_relative_to(folder):
            break
        if _held(_lock_path(folder)):
            raise OutputError(f"--out {out} is inside {folder}, which another drake-afc run is writing into: "
                              "choose a folder outside it")
    if out.is_dir():
        for root, _, names in os.walk(out):
            for name in names:
                if name.startswith(".") and name.endswith(".lock") and _held(Path(root) / name):
                    raise OutputError(f"--out {out} holds {Path(root) / name[1:-5]}, which another drake-afc run is "
                                      "writing into: choose another folder")


# ---------------------------------------------------------------------------------------------------------
# Claiming


@contextlib.contextmanager
def made_folders(folder: Path):
    """Makes ``folder`` and the folders above it that do not exist; when the block raises, removes those of them
    that are still empty (a failed run leaves no empty folders it made). Raises OutputError when one cannot be
    made."""
    made = []
    for path in [*reversed(folder.parents), folder]:
        if not path.exists():
            try:
                path.mkdir()
            except FileExistsError:
                continue  # made meanwhile by someone else: not ours to remove
            except OSError as error:
                _remove_empty(made)
                raise OutputError(f"cannot create the folder {path}: {error.strerror or error}") from None
            made.append(path)
    try:
        yield
    except BaseException:
        _remove_empty(made)
        raise


def _remove_empty(folders: list[Path]) -> None:
    for path in reversed(folders):
        with contextlib.suppress(OSError):
            path.rmdir()  # only an empty folder: what anyone else put there stays


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return False  # ours is not made yet: this process holds the lock and uses no such folder now
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True  # e.g. another user's process
    return True


def remove_stale(out: Path) -> None:
    """Removes what runs killed before left beside ``out`` (the caller holds its lock): the partial folders
    ``.<name>.partial-<pid>`` and the moved-aside folders ``.<name>.old-<pid>`` of processes that are gone, and only
    those that are a run's (a partial folder holds its owner file or a verified marker; a moved-aside folder a
    verified marker). A folder of a similar name that is not a run's (``.res.partial-mybackup``) stays."""
    prefix = glob.escape(str(out.parent / f".{out.name}."))
    for stale in glob.glob(prefix + "partial-*") + glob.glob(prefix + "old-*"):
        path = Path(stale)
        match = re.fullmatch(r"\.(?:partial|old)-([0-9]+)", path.name[len(out.name) + 1:])
        if match is None or path.is_symlink() or not path.is_dir() or _pid_alive(int(match[1])):
            continue
        owned = (path / PARTIAL_OWNER).is_file() if ".partial-" in path.name[len(out.name) + 1:] else False
        if owned or verified_marker(path) is not None:
            shutil.rmtree(path, ignore_errors=True)


_LOCK_TEXT = b"drake-afc lock\n"


@contextlib.contextmanager
def folder_lock(out: Path):
    """Holds an exclusive lock on the output folder ``out`` (absolute, its parent existing): a hidden
    ``.<name>.lock`` beside it, locked with flock (the kernel releases it however the process ends) and removed at
    the end. Raises OutputError when another process holds it, or when a file of that name is not a drake-afc
    lock."""
    path = _lock_path(out)
    try:
        while True:
            descriptor = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
            try:
                fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(descriptor)
                raise OutputError(f"--out {out}: another drake-afc run is writing into it (it holds {path}); wait "
                                  "for it to end or choose another folder") from None
            with contextlib.suppress(FileNotFoundError):
                if os.stat(path).st_ino == os.fstat(descriptor).st_ino:
                    break
            os.close(descriptor)  # the holder before unlinked the file between our open and flock: lock anew
        text = os.pread(descriptor, len(_LOCK_TEXT) + 1, 0)
        if text not in (b"", _LOCK_TEXT):
            os.close(descriptor)
            raise OutputError(f"--out {out}: {path} beside it is not a drake-afc lock file: choose another folder")
        os.pwrite(descriptor, _LOCK_TEXT, 0)
    except OSError as error:
        raise OutputError(f"--out {out}: cannot create or lock it: {error.strerror or error}") from None
    try:
        yield
    finally:
        path.unlink(missing_ok=True)
        os.close(descriptor)


@contextlib.contextmanager
def claimed_folder(out_dir, kind: str = "run", inputs=(), within: Path | None = None):
    """Yields ``out_dir`` as an absolute path, checked (check_out_dir), locked (folder_lock) and not inside or
    around another run's folder (check_no_nested_run) while the block runs; the stale leftovers beside it are
    removed (remove_stale). Folders made for its lock that are still empty when the block raises are removed."""
    out = check_out_dir(out_dir, kind, inputs)
    with made_folders(out.parent), folder_lock(out):
        out = check_out_dir(out_dir, kind, inputs)  # again: what it holds may have changed before we held the lock
        check_no_nested_run(out, within)
        remove_stale(out)
        yield out


def _moved_aside(out: Path) -> Path:
    return out.parent / f".{out.name}.old-{os.getpid()}"


def _check_replaceable(out: Path) -> None:
    """Raises OutputError unless the run folder ``out`` can be renamed (a mount point, an immutable folder or a
    read-only parent cannot): renamed aside and back with the signals deferred, so it is never left aside."""
    if not out.exists():
        return
    with signals_deferred():
        try:
            os.rename(out, _moved_aside(out))
        except OSError as error:
            raise OutputError(f"--out {out} cannot be replaced ({error.strerror or error}): choose another "
                              "folder") from None
        os.rename(_moved_aside(out), out)


@contextlib.contextmanager
def run_folder(out_dir, inputs=(), within: Path | None = None):
    """Claims the run folder ``out_dir`` (claimed_folder; ``within``: a sweep case's sweep folder) and yields an
    empty partial folder beside it to write into. On a normal exit the partial folder replaces ``out_dir`` whole
    (:func:`commit`); on an exception (or KeyboardInterrupt) it is removed, and an earlier ``out_dir`` is left as it
    was. What it writes is refused before the block runs when ``out_dir`` cannot be replaced or its parent not be
    written."""
    with claimed_folder(out_dir, "run", inputs, within) as out:
        _check_replaceable(out)
        partial = out.parent / f".{out.name}.partial-{os.getpid()}"
        try:
            # SIGINT and SIGTERM wait from before the folder exists until the clean-up below covers it: a Ctrl-C
            # landing as mkdir returns would otherwise leave the partial folder behind (seen under load).
            with signals_deferred():
                try:
                    partial.mkdir()
                    (partial / PARTIAL_OWNER).write_text(f"{os.getpid()}\n")
                except OSError as error:
                    raise OutputError(f"--out {out_dir}: cannot write {partial}: {error.strerror}") from None
            yield partial
            commit(partial, out)
        except BaseException:
            shutil.rmtree(partial, ignore_errors=True)  # gone already once committed
            raise


def commit(partial: Path, out: Path) -> None:
    """Renames ``partial`` to ``out``. An existing ``out`` is renamed aside first and checked there (nothing can
    be added to it through ``out`` any more): unless it is still an earlier run's folder (:func:`refusal`), it is
    renamed back and OutputError raised; else it is removed after the rename. SIGINT and SIGTERM wait meanwhile,
    and one received then is raised as a KeyboardInterrupt whose ``committed`` is ``out`` (a SIGKILL between the
    renames leaves both hidden beside ``out``, removed by the next claim)."""
    old = _moved_aside(out)
    with signals_deferred(committed=out):
        if os.path.lexists(out):
            try:
                os.rename(out, old)
            except OSError as error:
                raise OutputError(f"--out {out} cannot be replaced ({error.strerror or error})") from None
            reason = refusal(old, "run") if old.is_dir() and not old.is_symlink() else "is no longer a folder"
            if reason is not None:
                os.rename(old, out)
                raise OutputError(f"--out {out} {reason} by the end of the run, so it was not replaced and this "
                                  "run's outputs were discarded: choose a folder no one else writes into")
        (partial / PARTIAL_OWNER).unlink(missing_ok=True)
        try:
            os.rename(partial, out)
        except OSError as error:
            if error.errno in (errno.ENOTEMPTY, errno.EEXIST):
                raise OutputError(f"--out {out} was made by someone else during the run, so this run's outputs "
                                  "were discarded: choose a folder no one else writes into") from None
            raise
        shutil.rmtree(old, ignore_errors=True)
