"""numba's on-disk cache for the project's kernels: one compile per kernel across processes, no stale machine code.

The build plumbing of drake_afc.math.compiled_law, kept out of the math (a bottom layer, like drake_afc.validation:
it imports nothing of the package and no pydrake):

* :func:`compile_lock` / :func:`locked`: a kernel compiles (or loads its cached version) under a file lock beside
  numba's cache, so that processes starting together (pytest-xdist or Dask workers, or the compile helper) compile
  it once and the others load it, instead of writing the same cache files concurrently.
* :func:`start_helper` / :func:`stop_helper`: a second process that compiles a kernel into the cache meanwhile
  (numba's compiler holds a process-wide lock: a second process is the only way to use a second core).
* :func:`drop_stale_caches`: numba invalidates a function's cached machine code when *its own* source file
  changes, not when a kernel it calls or a constant it reads changes in another file. The kernels span several
  modules, so their cached versions are dropped whenever any source they depend on differs from the one they were
  compiled from.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

__all__ = ["compile_lock", "locked", "is_cached", "start_helper", "stop_helper", "drop_stale_caches"]

_lock_guard = threading.RLock()
_lock_depth: dict = {}


def cache_directory(dispatcher) -> str:
    """The directory of ``dispatcher``'s numba cache (a temporary directory where it has none)."""
    return getattr(getattr(dispatcher, "_cache", None), "cache_path", None) or tempfile.gettempdir()


@contextlib.contextmanager
def compile_lock(name: str, directory: str):
    """An exclusive lock, across processes, on the file ``drake_afc_compiled_law.NAME.lock`` in ``directory``
    (fcntl.flock; reentrant within the process; a no-op where fcntl is missing or the directory is not writable).
    One lock per function: a kernel's compile takes its callees' locks inside its own (the call graph orders them,
    so two processes cannot wait on each other)."""
    with _lock_guard:
        if _lock_depth.get(name):
            _lock_depth[name] += 1
            try:
                yield
            finally:
                _lock_depth[name] -= 1
            return
        try:
            import fcntl

            os.makedirs(directory, exist_ok=True)
            stream = open(os.path.join(directory, f"drake_afc_compiled_law.{name}.lock"), "a")
        except (ImportError, OSError):
            stream = None
        try:
            if stream is not None:
                fcntl.flock(stream, fcntl.LOCK_EX)
            _lock_depth[name] = 1
            yield
        finally:
            _lock_depth[name] = 0
            if stream is not None:
                stream.close()  # releases the lock


def locked(dispatcher, directory: str):
    """``dispatcher`` with its compile() (a new argument type: load the cached version or compile and write it)
    under :func:`compile_lock`. numba numbers a function's cached versions by the index it reads: two processes
    adding different versions at once would both write version 2, each index naming the other's machine code."""
    compile_signature, name = dispatcher.compile, dispatcher.py_func.__name__

    def compile(sig):
        with compile_lock(name, directory):
            return compile_signature(sig)

    dispatcher.compile = compile
    return dispatcher


def is_cached(dispatcher) -> bool:
    """Whether numba's cache holds an index for ``dispatcher`` (True where that cannot be told: no helper)."""
    try:
        return os.path.exists(dispatcher._cache._cache_file._index_path)
    except AttributeError:  # no cache (cache directory not writable) or another numba layout
        return True


def start_helper(code: str):
    """A process running ``code`` with the package importable (output discarded: a failure only costs time, the
    caller then compiles itself); None where it cannot start."""
    package_parent = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (package_parent, os.environ.get("PYTHONPATH")))))
    try:
        return subprocess.Popen([sys.executable, "-c", code], env=env, stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return None


def stop_helper(helper) -> None:
    """Ends the helper if it still runs and reaps it. Once the caller has loaded what the helper compiles, the
    helper has at most its exit left (it writes the cache under the kernel's lock, which the caller waited for); if
    the caller leaves early (an error or Ctrl-C), an orphan would go on compiling."""
    if helper.poll() is None:
        helper.terminate()
    helper.wait()


def sources_digest(sources) -> str:
    """A digest of the files ``sources`` (their names and contents)."""
    digest = hashlib.sha256()
    for path in sorted(Path(p) for p in sources):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def drop_stale_caches(dispatcher, sources, prefix: str) -> bool:
    """Drops numba's cached versions of every kernel whose cache file starts with ``prefix`` in ``dispatcher``'s
    cache directory when ``sources`` (the files they are compiled from, callees and constants included) differ from
    the ones of the last check there; returns whether it dropped them. Call before any of those kernels is first
    used in the process (e.g. when their modules are imported): numba reads its index at a kernel's first call."""
    directory = cache_directory(dispatcher)
    stamp = os.path.join(directory, f"{prefix}.sources")
    digest = sources_digest(sources)
    with compile_lock("sources", directory):
        try:
            if Path(stamp).read_text() == digest:
                return False
        except OSError:
            pass
        try:
            for entry in os.listdir(directory):
                if entry.startswith(prefix) and entry.endswith((".nbi", ".nbc")):
                    os.remove(os.path.join(directory, entry))
            Path(stamp).write_text(digest)
        except OSError:  # a cache directory that is not writable: numba does not write there either
            pass
    return True
