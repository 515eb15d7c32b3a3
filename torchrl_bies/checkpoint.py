"""Checkpoint files, in one place: atomic writes and safe loads.

Every file the project writes and reads back (run checkpoints, the S-MDP's per-epoch
``partial.pt``, saved ensembles, behaviour-policy snapshots and SAC checkpoints) holds
tensors, numbers, strings, ``None`` and lists/dicts of them only, so it loads with
``torch.load(weights_only=True)``: a crafted file cannot run code. A file that is
truncated, garbled, or holds anything else is refused with one line that names it and
says what to do.

Example:
    >>> import tempfile, pathlib, torch
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "run" / "checkpoint.pt"
    >>> atomic_save({"theta": torch.zeros(2), "iteration": 3, "config_key": "abc"}, path)
    >>> load_checkpoint(path, config_key="abc")["iteration"]
    3
    >>> _ = path.write_bytes(b"garbage")
    >>> load_checkpoint(path)  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    CheckpointError: .../checkpoint.pt is not a readable checkpoint (...): delete it, or pass resume=false ...
"""
from __future__ import annotations

import atexit
import contextlib
import csv
import errno
import fcntl
import io
import itertools
import json
import math
import os
import pickle
import shutil
import time
import uuid
from pathlib import Path

import torch

__all__ = ["atomic_save", "atomic_write_text", "atomic_copy", "load_checkpoint", "CheckpointError", "write_csv",
           "AppendedCsv", "write_json", "json_text", "json_safe", "file_lock", "remove_stale_temporaries",
           "remove_abandoned_builds", "lock_run_dir", "RunDirBusy", "write_error", "check_free_space"]


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used: unreadable, unsafe, or written by another configuration."""


def _atomic_write(path: str | os.PathLike, write) -> None:
    """``write(tmp)`` to a temporary file next to ``path`` (unique per writer), then ``os.replace``: a reader
    (or a run killed mid-write) sees the old file or the new one, never half of one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except (OSError, RuntimeError) as err:  # torch.save on a full disk: RuntimeError 'basic_ios::clear' or 'unexpected pos'
        raise write_error(path, err) from None
    finally:
        tmp.unlink(missing_ok=True)


def write_error(path: str | os.PathLike, err: BaseException) -> OSError:
    """An ``OSError`` with one line that names ``path`` and says why writing it failed and what to do: a
    full disk (also when torch's writer only says ``basic_ios::clear``), a folder that is not writable."""
    path = Path(path)
    folder = next((p for p in (path.parent, *path.parents) if p.exists()), Path("/"))
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        free = None
    code = getattr(err, "errno", None)
    if code in (errno.EACCES, errno.EPERM, errno.EROFS):
        return OSError(code, f"cannot write {path}: {os.strerror(code)} (for the data root, point "
                             f"TORCHRL_BIES_DATA at a writable folder)")
    if code == errno.ENOSPC or (free is not None and free < 64 << 20):
        return OSError(errno.ENOSPC, f"cannot write {path}: no space left on its disk "
                                     f"({(free or 0) >> 20} MB free): free some, or write elsewhere")
    first = str(err).strip().splitlines()[0] if str(err).strip() else ""
    return OSError(code or errno.EIO, f"cannot write {path} ({type(err).__name__}: {first})")


def check_free_space(folder: str | os.PathLike, needed: int, what: str) -> None:
    """Raises a one-line ``OSError`` (ENOSPC) when ``folder``'s disk has less than ``needed`` bytes free: a
    memory-mapped file written on a full disk kills the process (SIGBUS) instead of raising."""
    folder = Path(folder)
    existing = next((p for p in (folder, *folder.parents) if p.exists()), Path("/"))
    free = shutil.disk_usage(existing).free
    if free < needed:
        raise OSError(errno.ENOSPC, f"cannot write {what} under {folder}: it needs {needed >> 20} MB and its disk "
                                    f"has {free >> 20} MB free: free some, or point TORCHRL_BIES_DATA elsewhere")


def atomic_save(obj, path: str | os.PathLike) -> None:
    """``torch.save`` of ``obj`` to ``path``, atomically."""
    _atomic_write(path, lambda tmp: torch.save(obj, tmp))


def load_checkpoint(path: str | os.PathLike, map_location="cpu", config_key: str | None = None,
                    fix: str = "delete it, or pass resume=false to start over"):
    """Loads ``path`` with ``weights_only=True``.

    Args:
        path: the file.
        map_location: as for :func:`torch.load`.
        config_key: when given, the file's ``"config_key"`` must equal it (a checkpoint only resumes
            the run that wrote it).
        fix: what the error message tells the user to do.

    Raises:
        CheckpointError: the file is unreadable, holds objects a safe load refuses, or belongs to
            another configuration.
    """
    path = Path(path)
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        if "weights_only" in str(err) or "Unsupported global" in str(err):
            raise CheckpointError(f"{path} holds objects a safe load refuses (not written by this version of "
                                  f"torchrl_bies, or tampered with); it was not executed: {fix}") from None
        raise CheckpointError(f"{path} is not a readable checkpoint ({first}): {fix}") from None
    except (RuntimeError, OSError, EOFError, ValueError, KeyError, IndexError, TypeError) as err:
        first = str(err).strip().splitlines()[0].split(". ")[0] if str(err).strip() else type(err).__name__
        raise CheckpointError(f"{path} is not a readable checkpoint ({type(err).__name__}: {first}): {fix}") \
            from None
    if config_key is not None and (not isinstance(state, dict) or state.get("config_key") != config_key):
        raise CheckpointError(f"{path} belongs to a run with another configuration; pass resume=false to start "
                              f"over or choose another run directory (hydra.run.dir=...)")
    return state


def json_safe(obj):
    """``obj`` with every NaN/±inf float replaced by ``None`` (strict JSON has no NaN).

    >>> json_safe({"a": float("nan"), "b": [1.0, float("inf")], "c": "x"})
    {'a': None, 'b': [1.0, None], 'c': 'x'}
    """
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def atomic_write_text(text: str, path: str | os.PathLike) -> None:
    """``text`` to ``path``, atomically (the text twin of :func:`atomic_save`)."""
    _atomic_write(path, lambda tmp: tmp.write_text(text))


def atomic_copy(src: str | os.PathLike, dst: str | os.PathLike) -> Path:
    """``shutil.copy2`` of ``src`` to ``dst``, atomically: a copy killed midway leaves no half file at ``dst``."""
    _atomic_write(dst, lambda tmp: shutil.copy2(src, tmp))
    return Path(dst)


def write_csv(rows: list[dict], path: str | os.PathLike, fieldnames: list[str] | None = None) -> None:
    """``rows`` as CSV with a header, written atomically. ``fieldnames``: the columns (keys not in them are
    left out); default every key of the rows, in the order they first appear, so a column that only later
    rows have (a resumed run whose first rows were written before the column existed) is kept.

    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "m.csv"
    >>> write_csv([{"epoch": 1}, {"epoch": 2, "eval_length": 1000.0}], path)
    >>> path.read_text().splitlines()
    ['epoch,eval_length', '1,', '2,1000.0']
    """
    buf = io.StringIO(newline="")
    writer = csv.DictWriter(buf, fieldnames=fieldnames or _columns(rows), extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(buf.getvalue(), path)


def _columns(rows, known: list[str] | None = None) -> list[str]:
    """``known`` followed by the keys of ``rows`` it lacks, in the order they first appear."""
    return list(dict.fromkeys([*(known or []), *(k for row in rows for k in row)]))


class AppendedCsv:
    """A CSV file kept equal to what :func:`write_csv` writes of a growing list of rows, by appending: each
    :meth:`sync` adds the rows it has not written yet, one line each, so a run of n rows writes O(n) bytes in
    all instead of O(n²).

    The file is rewritten whole (atomically, :func:`write_csv`) only by the first :meth:`sync` of the
    object, which thereby drops whatever the file held beyond ``rows`` (a line written after the last
    checkpoint, or half of one) and adds what it lacks (a checkpoint written before its line), and when the
    header must grow: without ``fieldnames``, a column that only later rows have (:func:`write_csv` keeps it).

    Args:
        path: the file.
        fieldnames: the columns, as for :func:`write_csv`; default every key of the rows.

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "m.csv"
        >>> rows, csv_file = [{"epoch": 1}], AppendedCsv(path)
        >>> csv_file.sync(rows); rows.append({"epoch": 2}); csv_file.sync(rows)  # the second: one line appended
        >>> rows.append({"epoch": 3, "eval_length": 1000.0}); csv_file.sync(rows)  # a new column: rewritten
        >>> path.read_text().splitlines()
        ['epoch,eval_length', '1,', '2,', '3,1000.0']
    """

    def __init__(self, path: str | os.PathLike, fieldnames: list[str] | None = None):
        self.path, self.fieldnames = Path(path), fieldnames
        self._header: list[str] | None = None  # the file's, once this object wrote it
        self._written = 0  # rows in the file

    def sync(self, rows: list[dict]) -> None:
        """Makes the file hold ``rows`` (whose first rows it already holds, unless this is the first call)."""
        rewrite = self._header is None or len(rows) < self._written  # the first call, or rows taken back
        header = self.fieldnames or (_columns(rows) if rewrite else _columns(rows[self._written:], self._header))
        if rewrite or header != self._header:
            write_csv(rows, self.path, header)
        elif len(rows) > self._written:
            try:
                with open(self.path, "a", newline="") as f:
                    csv.DictWriter(f, fieldnames=header, extrasaction="ignore").writerows(rows[self._written:])
                    f.flush()
            except OSError as err:
                raise write_error(self.path, err) from None
        self._header, self._written = header, len(rows)


class JsonLines:
    """A file of rows, one JSON object per line, kept equal to a growing list of rows by appending (as
    :class:`AppendedCsv`): each :meth:`sync` adds the rows not written yet; the object's first sync rewrites
    the file whole (atomically), which drops whatever it held beyond ``rows``. Numbers come back exactly as
    they went in (ints as ints, floats to the last bit, ``NaN``/``±inf`` included); nothing but JSON is read.

    Example:
        >>> import tempfile
        >>> rows, lines = [{"iteration": 1, "alpha": 0.5}], JsonLines(Path(tempfile.mkdtemp()) / "h.jsonl")
        >>> lines.sync(rows); rows.append({"iteration": 2, "alpha": float("nan")}); lines.sync(rows)
        >>> lines.read(2)[1]["iteration"], JsonLines(lines.path).read(1)
        (2, [{'iteration': 1, 'alpha': 0.5}])
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._written: int | None = None  # rows in the file, once this object wrote it

    @staticmethod
    def _lines(rows: list[dict]) -> str:
        return "".join(json.dumps(row, allow_nan=True) + "\n" for row in rows)

    def sync(self, rows: list[dict]) -> None:
        """Makes the file hold ``rows`` (whose first rows it already holds, unless this is the first call)."""
        if self._written is None or len(rows) < self._written:
            atomic_write_text(self._lines(rows), self.path)
        elif len(rows) > self._written:
            try:
                with open(self.path, "a") as f:
                    f.write(self._lines(rows[self._written:]))
                    f.flush()
            except OSError as err:
                raise write_error(self.path, err) from None
        self._written = len(rows)

    def read(self, n: int) -> list[dict]:
        """The file's first ``n`` rows (a torn last line after them is ignored).

        Raises:
            CheckpointError: the file holds fewer than ``n`` whole rows."""
        rows = []
        try:
            with open(self.path) as f:
                for line in itertools.islice(f, n):
                    rows.append(json.loads(line))
        except FileNotFoundError:
            pass
        except (OSError, ValueError) as err:
            raise CheckpointError(f"{self.path} is not readable ({err}): pass resume=false to start over") from None
        if len(rows) < n:
            raise CheckpointError(f"{self.path} holds {len(rows)} rows, its checkpoint {n}: restore the file, "
                                  "or pass resume=false to start over")
        return rows


def json_text(obj) -> str:
    """``obj`` as strict JSON text (non-finite numbers as ``null``), as :func:`write_json` writes it.

    >>> print(json_text({"score": float("nan"), "seed": 0}))
    {
     "score": null,
     "seed": 0
    }
    """
    return json.dumps(json_safe(obj), indent=1, allow_nan=False)


def write_json(obj, path: str | os.PathLike) -> None:
    """Strict JSON (non-finite numbers as ``null``), written atomically."""
    atomic_write_text(json_text(obj), path)


@contextlib.contextmanager
def file_lock(target: str | os.PathLike):
    """An exclusive lock on ``<target>.lock`` (``fcntl.flock``) for building ``target``: a second process
    that needs the same missing dataset or S-MDP waits, then finds it built instead of building it too.
    The lock goes away with its process, so a killed build never leaves a stale lock.

    >>> import tempfile, pathlib
    >>> with file_lock(pathlib.Path(tempfile.mkdtemp()) / "model.pt"):
    ...     pass
    """
    lock = Path(f"{os.fspath(target)}.lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temporaries(folder: str | os.PathLike, prefix: str = ".tmp-", max_age_s: float = 86_400) -> int:
    """Deletes ``<folder>/<prefix><pid>-…`` entries left by killed writers (their process is gone), and
    entries without a pid older than ``max_age_s``; returns how many were removed."""
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    removed = 0
    for entry in folder.glob(f"{prefix}*"):
        tag = entry.name[len(prefix):].split("-", 1)[0]
        stale = not _pid_alive(int(tag)) if tag.isdigit() else time.time() - entry.stat().st_mtime > max_age_s
        if stale:
            shutil.rmtree(entry, ignore_errors=True) if entry.is_dir() else entry.unlink(missing_ok=True)
            removed += 1
    return removed


def _lock_free(lock: Path) -> bool:
    """Whether nobody holds ``lock`` (probed with a non-blocking ``flock``, released at once)."""
    try:
        with open(lock, "a") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(fh, fcntl.LOCK_UN)
    except BlockingIOError:
        return False
    except OSError:  # cannot even open it (a read-only root): leave the entry alone
        return False
    return True


def remove_abandoned_builds(folder: str | os.PathLike, held: bool = False, max_age_s: float = 86_400) -> int:
    """Deletes ``<folder>/<target>.tmp-…`` entries (a buffer's ``<name>.tmp-<hex>`` folder of ≈117 MB per
    1M rows, ``partial.pt.tmp-<pid>-<hex>``, ``checkpoint.pt.tmp-…``) whose writer is gone; returns how
    many were removed.

    A writer is known gone when ``held`` (the caller holds the lock every writer of ``folder`` holds), or
    when ``<folder>/<target>.lock`` is free (its builder held it while writing; ``flock`` sees holders on
    other hosts of a shared root too). An entry without such a lock is judged by the pid in its name
    (``.tmp-<pid>-…``, this host's processes) or, without one, by its age.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    removed = 0
    for entry in folder.glob("*.tmp-*"):
        target, _, tag = entry.name.partition(".tmp-")
        lock = folder / f"{target}.lock"
        pid = tag.split("-", 1)[0] if "-" in tag else ""
        if held:
            stale = True
        elif lock.is_file():
            stale = _lock_free(lock)
        elif pid.isdigit():
            stale = not _pid_alive(int(pid))
        else:
            stale = time.time() - entry.stat().st_mtime > max_age_s
        if stale:
            shutil.rmtree(entry, ignore_errors=True) if entry.is_dir() else entry.unlink(missing_ok=True)
            removed += 1
    return removed


class RunDirBusy(RuntimeError):
    """Another process runs in this run directory."""


_HELD_RUN_DIR: dict[str, object] = {}  # run directory -> the open lock file this process holds


@atexit.register
def _release_run_dirs() -> None:
    """Closes the held lock files at exit (the process ending releases them anyway; this spares the
    interpreter's unclosed-file warning)."""
    for fh in _HELD_RUN_DIR.values():
        fh.close()
    _HELD_RUN_DIR.clear()


def lock_run_dir(run_dir: str | os.PathLike) -> None:
    """Takes ``<run_dir>/.run.lock`` (``flock``, non-blocking) for the rest of this process's run; a second
    run on the same directory gets :class:`RunDirBusy` with one line instead of interleaving its checkpoint
    and logger files with the first's. A process runs one run at a time (Hydra's jobs are sequential per
    process), so taking a directory releases the one it held before; the lock also goes with the process.

    >>> import tempfile, pathlib
    >>> run = pathlib.Path(tempfile.mkdtemp())
    >>> lock_run_dir(run); lock_run_dir(run)  # the same process may take it again
    """
    run_dir = Path(run_dir).resolve()
    if str(run_dir) in _HELD_RUN_DIR:
        return
    for fh in _HELD_RUN_DIR.values():
        fh.close()  # closing the file releases its flock
    _HELD_RUN_DIR.clear()
    run_dir.mkdir(parents=True, exist_ok=True)
    fh = open(run_dir / ".run.lock", "a+")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        owner = fh.read().strip() or "unknown"
        fh.close()
        raise RunDirBusy(f"{run_dir} is in use by another run (pid {owner}): wait for it to end, or give this run "
                         f"another directory (hydra.run.dir=...)") from None
    fh.seek(0)
    fh.truncate()
    fh.write(f"{os.getpid()}\n")
    fh.flush()
    _HELD_RUN_DIR[str(run_dir)] = fh
