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
import subprocess
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

__all__ = ["Job", "run_queue", "queue_status"]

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


def _launch(job: Job, threads: int, cwd: Path | None) -> tuple[int, float]:
    job.log.parent.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    t0 = time.perf_counter()
    with open(job.log, "a") as f:
        rc = subprocess.run(list(job.cmd), cwd=cwd, env=env, stdout=f, stderr=subprocess.STDOUT).returncode
    return rc, time.perf_counter() - t0


def run_queue(jobs: Sequence[Job], n_jobs: int, threads: int, cwd: Path | None = None,
              on_skip: Callable[[Job], None] | None = None) -> Iterator[tuple[Job, int, float]]:
    """Runs the unfinished ``jobs``, ``n_jobs`` at a time with ``threads`` torch threads each.

    Yields ``(job, returncode, seconds)`` as each job ends (in the order they end, so a caller can
    archive a finished run while a longer one goes on). Whenever a slot is free the first job in
    ``jobs`` order whose prerequisite exists starts. A job whose prerequisite failed, or was itself
    skipped, is passed to ``on_skip`` and not run.

    Raises:
        ValueError: before anything runs, if ``n_jobs < 1`` or a job needs a product that is neither
            there nor made by any job in the queue (it would wait forever).
    """
    if n_jobs < 1:
        raise ValueError(f"n_jobs must be ≥ 1, got {n_jobs}")
    made = {job.done for job in jobs}
    orphans = [job for job in jobs if job.after is not None and job.after not in made and not job.after.is_file()]
    if orphans:
        raise ValueError(f"{len(orphans)} job(s) need a product no job makes, e.g. {orphans[0].after} for "
                         f"{orphans[0].done}")
    pending = [job for job in jobs if not job.finished]
    lost: set[Path] = set()  # products that will not appear: their job failed or was skipped
    running = {}
    with ThreadPoolExecutor(n_jobs) as pool:
        while pending or running:
            while skipped := [j for j in pending if j.after in lost]:  # to a fixed point: chains of jobs
                for job in skipped:
                    pending.remove(job)
                    lost.add(job.done)
                    if on_skip is not None:
                        on_skip(job)
            while len(running) < n_jobs:
                ready = next((j for j in pending if j.after is None or j.after.is_file()), None)
                if ready is None:
                    break
                pending.remove(ready)
                running[pool.submit(_launch, ready, threads, cwd)] = ready
            if not running:  # what is left waits on itself (a cycle): it can never start
                for job in pending:
                    if on_skip is not None:
                        on_skip(job)
                return
            ended, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in ended:
                job = running.pop(future)
                rc, seconds = future.result()
                if rc or not job.finished:
                    lost.add(job.done)
                    rc = rc or 1  # exited 0 without its product: a failure, never silently finished
                yield job, rc, seconds


def queue_status(jobs: Sequence[Job]) -> list[tuple[Job, str]]:
    """Each job's state without running anything: ``finished``, ``started`` (its log exists; the
    log's last line is appended, e.g. the S-MDP epoch it reached) or ``pending``.

    Example:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> _ = (d / "a.log").write_text("epoch 1/40\\nepoch 2/40\\n")
        >>> jobs = [Job("S-MDP", [], d / "a", d / "a.log"), Job("runs", [], d / "b", d / "b.log")]
        >>> [state for _, state in queue_status(jobs)]
        ['started: epoch 2/40', 'pending']
    """
    states = []
    for job in jobs:
        if job.finished:
            states.append((job, "finished"))
        elif job.log.is_file():
            lines = [line.strip() for line in job.log.read_text(errors="replace").splitlines() if line.strip()]
            states.append((job, f"started: {_LOG_PREFIX.sub('', lines[-1])[:120]}" if lines else "started"))
        else:
            states.append((job, "pending"))
    return states
