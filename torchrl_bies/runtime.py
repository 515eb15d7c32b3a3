"""Process-wide numeric settings the entry points apply (``examples/``, ``benchmarks/``), and where a
process runs (:func:`machine_name`, :func:`library_versions`), which every run records.

A trained ensemble carries weights and activations of ~1e-39 and below (weight decay
drives them there). On x86 CPUs arithmetic on such *denormal* floats is many times
slower than on normal ones: on the hopper-medium S-MDP one training minibatch took
46 ms with denormals and 30 ms flushed to zero (1 thread; a fresh ensemble: 24 ms),
and the real trainings slowed down epoch after epoch. Flushing them to zero changes
nothing that matters at float32 precision.

Call :func:`flush_denormals` once at the start of your own scripts too.

Threads: torch's default (one thread per core it sees) oversubscribes the machine as
soon as two runs share it (a joblib sweep, a Slurm node): on 2 cores, two jobs at 2
threads each ran an ensemble training step 5× slower than two at 1 thread.
:func:`configure_threads` gives each run the CPUs this process may use (affinity and
cgroup quota) divided by the number of jobs running side by side.

Example:
    >>> from torchrl_bies.runtime import flush_denormals, configure_threads
    >>> flush_denormals() in (True, False)
    True
    >>> configure_threads("auto", jobs=10 ** 6)  # more jobs than CPUs: one thread each
    1
"""
from __future__ import annotations

import contextlib
import itertools
import logging
import math
import os
import platform
import sys
import time
from pathlib import Path

import torch

from torchrl_bies import mkl_dispatch

log = logging.getLogger(__name__)

__all__ = ["flush_denormals", "available_cpus", "configure_threads", "busy_cpus", "intra_op_threads", "child_threads",
           "launcher_jobs", "machine_name",
           "has_bfloat16_units",
           "library_versions", "provenance", "show_bars", "module_device"]


def flush_denormals() -> bool:
    """Denormal floats are flushed to zero on CPU from now on (this process); ``False`` where the
    CPU does not support it (the setting does not concern CUDA kernels)."""
    return torch.set_flush_denormal(True)


def _cgroup_cpu_quota(root: Path = Path("/sys/fs/cgroup")) -> float | None:
    """CPUs allowed by the cgroup CPU quota (v2 ``cpu.max``, v1 ``cpu.cfs_quota_us``), ``None`` if unlimited."""
    try:
        quota, period = (root / "cpu.max").read_text().split()[:2]
        return None if quota == "max" else int(quota) / int(period)
    except (OSError, ValueError):
        pass
    try:
        quota = int((root / "cpu" / "cpu.cfs_quota_us").read_text())
        period = int((root / "cpu" / "cpu.cfs_period_us").read_text())
        return None if quota <= 0 else quota / period
    except (OSError, ValueError):
        return None


def available_cpus() -> int:
    """The CPUs this process may use: its affinity mask, capped by the cgroup quota (≥ 1)."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        n = os.cpu_count() or 1
    quota = _cgroup_cpu_quota()
    if quota is not None:
        n = min(n, max(1, math.floor(quota)))
    return max(1, n)


def machine_name() -> str:
    """The CPU model (``/proc/cpuinfo``'s ``model name``, else :func:`platform.processor`, else the
    architecture), the vector instructions torch's CPU kernels use (e.g. ``"AMD EPYC, torch AVX2"``) and,
    where :mod:`torchrl_bies.mkl_dispatch` made MKL take its Intel path on an AMD CPU, ``", MKL Intel path"``:
    where a run ran, recorded because float rounding differs between CPUs and kernels (a virtual machine may
    hide the model).

    >>> f", torch {torch.backends.cpu.get_cpu_capability()}" in machine_name()
    True
    """
    model = None
    try:
        model = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                      if line.startswith("model name")), None)
    except OSError:
        pass
    model = model or platform.processor() or platform.machine() or "unknown"
    mkl = ", MKL Intel path" if mkl_dispatch.STATE["active"] else ""
    return f"{model}, torch {torch.backends.cpu.get_cpu_capability()}{mkl}"


def has_bfloat16_units(device: torch.device | str = "cpu", cpuinfo: str | None = None) -> bool:
    """Whether ``device`` multiplies bfloat16 matrices in hardware: a CUDA device of compute capability
    ≥ 8.0, or a CPU with AVX512-BF16 or AMX-BF16 (``/proc/cpuinfo``'s flags, or ``cpuinfo``'s text);
    elsewhere bfloat16 matmuls are emulated and slower than float32.

    >>> has_bfloat16_units("cpu", cpuinfo="flags : fpu avx2 avx512f avx512_bf16"), has_bfloat16_units("cpu", cpuinfo="flags : avx2")
    (True, False)
    """
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.get_device_capability(device)[0] >= 8
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return False
    flags = next((line.split(":", 1)[1].split() for line in cpuinfo.splitlines() if line.startswith("flags")), [])
    return "avx512_bf16" in flags or "amx_bf16" in flags


#: the distributions whose versions decide a generated dataset's bits and a run's arithmetic
RECORDED_LIBRARIES = ("torch", "torchrl", "tensordict", "gymnasium", "mujoco", "numpy")


def library_versions() -> dict[str, str | None]:
    """The installed version of each of :data:`RECORDED_LIBRARIES` (``None``: not installed).

    >>> sorted(library_versions()) == sorted(RECORDED_LIBRARIES) and library_versions()["torch"] is not None
    True
    """
    from importlib.metadata import PackageNotFoundError, version

    found = {}
    for name in RECORDED_LIBRARIES:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = None
    return found


def provenance() -> dict:
    """Where this process runs, as a run records it: ``{"machine": machine_name(), "versions":
    library_versions()}``."""
    return {"machine": machine_name(), "versions": library_versions()}


def launcher_jobs() -> int:
    """How many jobs of this Hydra run execute side by side: the launcher's ``n_jobs`` in a multirun
    (joblib), else 1. ``n_jobs ≤ 0`` (joblib's "all CPUs") counts as one job per CPU."""
    try:
        from hydra.core.hydra_config import HydraConfig

        n = HydraConfig.get().launcher.get("n_jobs")
    except (ImportError, ValueError, AttributeError):  # not inside a Hydra job
        return 1
    if n is None:
        return 1
    n = int(n)
    return available_cpus() if n <= 0 else n


def busy_cpus(interval: float = 0.2) -> float:
    """How many of this process's CPUs other work keeps busy now: their non-idle share over ``interval``
    seconds (``/proc/stat``; this process sleeps meanwhile), summed; 0.0 where that cannot be read.

    Example:
        >>> 0.0 <= busy_cpus(0.05) <= available_cpus() + 0.5
        True
    """
    try:
        cpus = {f"cpu{i}" for i in os.sched_getaffinity(0)}
    except AttributeError:
        return 0.0

    def sample():
        out = {}
        with open("/proc/stat") as f:
            for line in f:
                name, *fields = line.split()
                if name in cpus:
                    values = [int(x) for x in fields[:8]]
                    out[name] = (sum(values), values[3] + values[4])  # total, idle + iowait
        return out

    try:
        a = sample()
        time.sleep(interval)
        b = sample()
    except (OSError, ValueError):
        return 0.0
    busy = 0.0
    for name in a.keys() & b.keys():
        total, idle = b[name][0] - a[name][0], b[name][1] - a[name][1]
        busy += 0.0 if total <= 0 else 1.0 - idle / total
    return busy


def configure_threads(threads: int | str = "auto", jobs: int = 1, busy: float | None = None) -> int:
    """Sets torch's intra-op threads (and ``OMP_NUM_THREADS``/``MKL_NUM_THREADS`` for child processes);
    returns the number set.

    Args:
        threads: a positive int, or ``"auto"``: ``$OMP_NUM_THREADS`` when the process started with it
            set (the user or the scheduler chose), else :func:`available_cpus` // ``jobs``, less the CPUs
            other work keeps busy (at least 1; the log says so when it takes any off).
        jobs: runs sharing the machine (see :func:`launcher_jobs`).
        busy: CPUs busy with other work (default :func:`busy_cpus`, measured only when needed). A number
            of threads above what is free is set as asked, with a warning: more threads than free cores
            run slower than fewer (on 2 cores beside another job, 10 ES iterations took 195 s at 2 threads
            and 86 s at 1).
    """
    def free(busy):  # the CPUs other work leaves (≥ 1) and how many it keeps busy
        busy = busy_cpus() if busy is None else busy
        return max(1, math.floor(available_cpus() - busy + 0.25)), round(busy)

    if threads == "auto":
        n = max(1, available_cpus() // max(1, int(jobs)))
        if _USER_THREADS.isdigit() and int(_USER_THREADS) > 0:
            n = int(_USER_THREADS)
        elif n > 1 and (left := free(busy))[0] < n:
            log.info("threads=auto: %d of %d CPUs are busy with other work: %d thread(s)", left[1],
                     available_cpus(), left[0])
            n = left[0]
    elif isinstance(threads, int) and not isinstance(threads, bool) and threads > 0:
        n = threads
        if n > 1 and (left := free(busy))[0] < n:
            log.warning("threads=%d oversubscribes this machine: %d of its %d CPUs are busy with other work "
                        "(threads=auto would take %d)", n, left[1], available_cpus(), left[0])
    else:
        raise ValueError(f"threads must be a positive integer or 'auto', got {threads!r}")
    torch.set_num_threads(n)
    os.environ["OMP_NUM_THREADS"] = os.environ["MKL_NUM_THREADS"] = str(n)
    return n


@contextlib.contextmanager
def intra_op_threads(n: int):
    """torch's intra-op threads set to ``n`` inside the block, restored after: a block of work that runs
    its own threads (e.g. :class:`~torchrl_bies.es.problem.SMDPProblem`'s ``workers``) at one torch
    thread each, instead of each op spreading over every core as well.

    Example:
        >>> before = torch.get_num_threads()
        >>> with intra_op_threads(1):
        ...     torch.get_num_threads()
        1
        >>> torch.get_num_threads() == before
        True
    """
    before = torch.get_num_threads()
    if before != n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


#: the variables a numeric library reads its thread count from when it loads (OpenMP, which torch's CPU ops
#: use, numpy's OpenBLAS and MKL): a child process's must be set before it starts
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def child_threads(n: int):
    """Processes started inside the block run every numeric library at ``n`` threads; this process's
    environment is restored after (its own libraries, loaded already, are not affected).

    For worker pools that split the cores between them: each worker's torch *and* numpy must stay at one
    thread. Left alone, a spawned worker's OpenBLAS takes every core (or the ``OMP_NUM_THREADS`` that
    :func:`configure_threads` exports), and on 2 cores two data-collection workers whose small float64
    GEMMs each spread over both cores generated 400k hopper transitions 3.8× slower (272 s against 71 s).

    Example:
        >>> import subprocess, sys
        >>> with child_threads(1):
        ...     subprocess.run([sys.executable, "-c", "import os; print(os.environ['OPENBLAS_NUM_THREADS'])"],
        ...                    capture_output=True, text=True).stdout.strip()
        '1'
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    before = {name: os.environ.get(name) for name in THREAD_VARIABLES}
    os.environ.update({name: str(n) for name in THREAD_VARIABLES})
    try:
        yield
    finally:
        for name, value in before.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


#: ``$OMP_NUM_THREADS`` as the process started with it: the user's or the scheduler's choice, which
#: ``threads="auto"`` honours (what :func:`configure_threads` exports later is not such a choice)
_USER_THREADS = os.environ.get("OMP_NUM_THREADS", "")


def module_device(module, default: str | torch.device = "cpu") -> torch.device:
    """The device a module computes on: its first parameter's, else its first buffer's, else ``default`` (a
    module with neither, or a plain callable).

    Example:
        >>> module_device(torch.nn.Linear(2, 1)), module_device(torch.nn.Tanh(), "cpu")
        (device(type='cpu'), device(type='cpu'))
    """
    tensor = next(itertools.chain(module.parameters(), module.buffers()), None) \
        if isinstance(module, torch.nn.Module) else None
    return torch.device(default) if tensor is None else tensor.device


def show_bars(progress: bool) -> bool:
    """Whether to draw tqdm bars: asked for, and stderr is a terminal. Written to a file (nohup, Slurm), bars
    would fill it with carriage-return frames; the loops log a line per epoch or per ~5 % instead."""
    return bool(progress) and sys.stderr.isatty()
