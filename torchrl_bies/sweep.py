"""A resumable queue of subprocess jobs with prerequisites: the engine of ``examples/sweep.py``.

A sweep of the paper's tables is one S-MDP per (task, seed) and a run per method on it. Run
stage by stage (every S-MDP, then every run), the first table cell of a 12-task sweep fills
after *all* 36 S-MDPs, about 40 hours on 2 cores. :func:`run_queue` instead takes the jobs in
their given order and starts, whenever a slot is free, the **first job whose prerequisite is
finished**: with the jobs listed S-MDP(task, seed) then its runs, a finished S-MDP's runs go
before the next S-MDP, so cells fill (task, seed) after (task, seed) and a kill loses at most
the jobs in flight (each resumes from its own checkpoints when the sweep is started again).

A job is *finished* when its product file exists (``summary.json``, ``smdp_report.json``);
nothing else is recorded, so rerunning a sweep skips exactly the finished jobs. A job whose
prerequisite failed is skipped (the others go on) and reported; the queue never waits on a
prerequisite that no job in it makes.

Example:
    >>> import sys, tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> write = lambda p: [sys.executable, "-c", f"open({str(p)!r}, 'w').close()"]
    >>> model = Job("S-MDP", write(d / "model"), d / "model", d / "model.log")
    >>> run = Job("runs", write(d / "run"), d / "run", d / "run.log", after=model.done)
    >>> [(job.done.name, rc) for job, rc, _ in run_queue([run, model], n_jobs=2, threads=1)]
    [('model', 0), ('run', 0)]
    >>> list(run_queue([run, model], n_jobs=2, threads=1))  # rerun: both finished
    []
"""
from __future__ import annotations

import os
import re
import statistics
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

__all__ = ["Job", "run_queue", "queue_status", "time_left"]

#: a logging prefix such as Hydra's ``[2026-12-15 08:52:42,143][torchrl_bies.models.trainer][INFO] - ``
_LOG_PREFIX = re.compile(r"^(\[[^\]]*\])+ - ")


@dataclass(frozen=True)
class Job:
    """One subprocess of a sweep.

    Args:
        kind: what it is, for messages (``"S-MDP"``, ``"runs"``).
        cmd: the command line, run from the repository root.
        done: its product; the job is finished when this file exists.
        log: where its stdout and stderr go (appended, so a resumed job keeps its history).

    Keyword Args:
        after: the product of the job it needs (``None``: none); it starts once that file exists.
    """

    kind: str
    cmd: Sequence[str]
    done: Path
    log: Path
    after: Path | None = None

    @property
    def finished(self) -> bool:
        return self.done.is_file()


def _start(job: Job, threads: int, cwd: Path | None) -> subprocess.Popen | int:
    """Starts ``job`` with its output appended to its log; an ``int`` exit status if it cannot start."""
    job.log.parent.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    with open(job.log, "a") as f:
        try:
            return subprocess.Popen(list(job.cmd), cwd=cwd, env=env, stdout=f, stderr=subprocess.STDOUT)
        except OSError as err:  # no such program, not executable: this job fails, the queue goes on
            f.write(f"cannot start {job.cmd[0]!r}: {err}\n")
            return 127


def _stop(procs, grace: float = 10.0) -> None:
    """Terminates the jobs still running (SIGTERM, then SIGKILL after ``grace`` seconds) and reaps them."""
    for proc in procs:
        if proc.poll() is None:
            proc.terminate()
    deadline = time.monotonic() + grace
    for proc in procs:
        try:
            proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run_queue(jobs: Sequence[Job], n_jobs: int, threads: int, cwd: Path | None = None,
              on_skip: Callable[[Job, str], None] | None = None,
              poll: float = 0.2) -> Iterator[tuple[Job, int, float]]:
    """Runs the unfinished ``jobs``, ``n_jobs`` at a time with ``threads`` torch threads each.

    Yields ``(job, returncode, seconds)`` as each job ends (in the order they end, so a caller can
    archive a finished run while a longer one goes on); a job whose product appeared while it waited
    (another sweep made it) is yielded with ``seconds == 0`` and not run. Whenever a slot is free the
    first job in ``jobs`` order whose prerequisite exists starts. The product decides, not the exit
    status (which is yielded as it is): a job that exits non-zero but wrote its product counts as
    finished, one that exits 0 without it failed (check ``job.finished``), and a job whose
    prerequisite will not appear (failed, or itself skipped) is passed to ``on_skip(job, why)`` and
    not run.

    Jobs still running when the generator is left early (closed, an exception in the caller,
    ``KeyboardInterrupt``, ``SystemExit`` from a signal handler) are terminated, never left behind.

    Raises:
        ValueError: before anything runs, if ``n_jobs < 1``, two jobs make the same product, or a job
            needs a product that is neither there nor made by any job in the queue.
    """
    if n_jobs < 1:
        raise ValueError(f"n_jobs must be ≥ 1, got {n_jobs}")
    made = [job.done for job in jobs]
    if len(set(made)) < len(made):
        twice = next(done for done in made if made.count(done) > 1)
        raise ValueError(f"two jobs make the same product {twice}: list each job once")
    orphans = [job for job in jobs if job.after is not None and job.after not in made and not job.after.is_file()]
    if orphans:
        raise ValueError(f"{len(orphans)} job(s) need a product no job makes, e.g. {orphans[0].after} for "
                         f"{orphans[0].done}")
    pending = [job for job in jobs if not job.finished]
    lost: set[Path] = set()  # products that will not appear: their job failed or was skipped
    running: dict[subprocess.Popen, tuple[Job, float]] = {}
    try:
        while pending or running:
            while skipped := [j for j in pending if j.after in lost]:  # to a fixed point: chains of jobs
                for job in skipped:
                    pending.remove(job)
                    lost.add(job.done)
                    if on_skip is not None:
                        on_skip(job, f"it needs {job.after}, which failed or was skipped")
            while len(running) < n_jobs:
                ready = next((j for j in pending if j.after is None or j.after.is_file()), None)
                if ready is None:
                    break
                pending.remove(ready)
                if ready.finished:
                    yield ready, 0, 0.0
                    continue
                proc = _start(ready, threads, cwd)
                if isinstance(proc, int):
                    lost.add(ready.done)
                    yield ready, proc, 0.0
                    continue
                running[proc] = (ready, time.monotonic())
            if not running:
                if pending and not any(j.after is None or j.after.is_file() or j.after in lost for j in pending):
                    for job in pending:  # what is left waits on itself (a cycle): it can never start
                        if on_skip is not None:
                            on_skip(job, "its prerequisites wait on each other")
                    return
                continue
            ended = [proc for proc in running if proc.poll() is not None]
            if not ended:
                time.sleep(poll)
                continue
            for proc in ended:
                job, t0 = running.pop(proc)
                if not job.finished:  # whatever its exit status: without its product it failed
                    lost.add(job.done)
                yield job, proc.returncode, time.monotonic() - t0
    finally:
        _stop(list(running))


def queue_status(jobs: Sequence[Job]) -> list[tuple[Job, str]]:
    """Each job's state without running anything: ``finished``, ``unfinished`` (its log exists: it
    runs, or was killed or failed; the log's last line is appended, e.g. the S-MDP epoch it reached)
    or ``pending``.

    Example:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> _ = (d / "a.log").write_text("epoch 1/40\\nepoch 2/40\\n")
        >>> jobs = [Job("S-MDP", [], d / "a", d / "a.log"), Job("runs", [], d / "b", d / "b.log")]
        >>> [state for _, state in queue_status(jobs)]
        ['unfinished: epoch 2/40', 'pending']
    """
    states = []
    for job in jobs:
        if job.finished:
            states.append((job, "finished"))
        elif job.log.is_file():
            lines = [line.strip() for line in job.log.read_text(errors="replace").splitlines() if line.strip()]
            states.append((job, f"unfinished: {_LOG_PREFIX.sub('', lines[-1])[:120]}" if lines else "unfinished"))
        else:
            states.append((job, "pending"))
    return states


def time_left(left: Sequence[Sequence[str]], timed: Iterable[tuple[Sequence[str], float]],
              n_jobs: int) -> float | None:
    """An estimate of the wall seconds the jobs ``left`` take, ``n_jobs`` side by side.

    Each job is described by a key from general to specific, e.g. ``("runs", "bies", "hopper",
    "random")``. A job left takes the median duration of the ``timed`` (finished) jobs that share
    the longest prefix of its key, at least its first element (its kind), so a run is timed by
    the same method on the same task if one finished, else on the same env, else by the method,
    else by every run. The estimate is the sum over the jobs left divided by ``n_jobs`` (the
    slots kept busy), or the longest job left if that is longer (one job does not split over
    slots). It ignores the time a run waits for its S-MDP (an S-MDP and its runs form a chain),
    so it is a lower bound when the queue stalls. ``None`` if a job left has no finished job of
    its kind to go by.

    Example:
        >>> timed = [(("S-MDP", "medium"), 4000.0), (("S-MDP", "medium"), 5000.0),
        ...          (("runs", "bies", "hopper"), 100.0), (("runs", "bies", "walker2d"), 300.0)]
        >>> time_left([("S-MDP", "mixed")] * 2 + [("runs", "bies", "hopper"), ("runs", "bies", "halfcheetah")],
        ...           timed, n_jobs=2)  # (2 × 4500 + 100 + 200) / 2
        4650.0
        >>> time_left([("S-MDP", "mixed")], timed, n_jobs=2)  # one job: its own time, not half of it
        4500.0
        >>> time_left([("S-MDP", "mixed")], [], n_jobs=2) is None
        True
    """
    if n_jobs < 1:
        raise ValueError(f"n_jobs must be ≥ 1, got {n_jobs}")
    by_prefix: dict[tuple[str, ...], list[float]] = {}
    for key, seconds in timed:
        for depth in range(1, len(key) + 1):
            by_prefix.setdefault(tuple(key[:depth]), []).append(float(seconds))
    each = []
    for key in left:
        match = next((by_prefix[tuple(key[:depth])] for depth in range(len(key), 0, -1)
                      if tuple(key[:depth]) in by_prefix), None)
        if match is None:
            return None
        each.append(statistics.median(match))
    return max(sum(each) / n_jobs, max(each, default=0.0))
