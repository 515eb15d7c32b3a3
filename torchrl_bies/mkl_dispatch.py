"""oneMKL's Intel code path on AMD CPUs: the same float32 kernels as on an Intel CPU, and 2× faster matmuls.

oneMKL, linked into torch's CPU wheels, picks its kernels by CPU vendor: on a CPU it identifies as Intel
(``mkl_serv_intel_cpu_true``) the ones for the CPU's instruction set (AVX-512 where there is one), elsewhere
a generic path. So on an AMD CPU every float32 matmul is slower, and it rounds differently from the same
matmul on an Intel CPU with the same instructions. Measured on a 2-core AMD EPYC with AVX-512 (torch 2.13.0,
oneMKL 2024.0): a hopper-sized ensemble layer, ``[7, 256, 201] × [7, 201, 200]``, takes 1.8 ms instead of
3.8 ms at one thread, and the first edition's datasets, whose behaviour policies ran in float32, come out bit
for bit as on the Intel Xeon they were made on (``docs/datasets_v0.md``); without it they do not.

:func:`enable` makes MKL dispatch as on an Intel CPU: it compiles a two-function library that answers
"Intel" into a private temporary folder (with the system's C compiler) and loads it into the process's
global symbol scope *before torch is imported*, so that torch's MKL resolves the two functions to it. It
runs when ``torchrl_bies`` is imported, on x86-64 Linux with an AMD CPU, unless ``TORCHRL_BIES_MKL_DISPATCH=off``;
elsewhere, or when torch was imported first, or with no C compiler, it does nothing and :data:`STATE` says
why. Nothing is cached between processes (no native code is ever loaded from a file another process could
have written). :func:`torchrl_bies.runtime.machine_name` records it (``"…, MKL Intel path"``), because it
changes a run's bits on that machine.

For a process that cannot import ``torchrl_bies`` first (an older checkout regenerating the first edition's
data), build the library and preload it::

    python scripts/build_mkl_preload.py /tmp/libmkl_intel_dispatch.so
    LD_PRELOAD=/tmp/libmkl_intel_dispatch.so python examples/generate_datasets.py --env hopper --level medium

This module imports nothing heavy (no torch): it must run before torch is loaded.
"""
from __future__ import annotations

import ctypes
import logging
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

log = logging.getLogger(__name__)

#: ``auto`` (the default: on an AMD CPU) or ``off``
ENV_VAR = "TORCHRL_BIES_MKL_DISPATCH"
CHOICES = ("auto", "off")

#: the library: MKL asks these two whether the CPU is an Intel one
SOURCE = "int mkl_serv_intel_cpu_true(void) { return 1; }\nint mkl_serv_intel_cpu(void) { return 1; }\n"

#: ``{"active": bool, "reason": str}``: whether this process's MKL takes the Intel path, and why (not)
STATE: dict = {"active": False, "reason": "not tried"}


def cpu_vendor() -> str | None:
    """``/proc/cpuinfo``'s ``vendor_id`` (``"AuthenticAMD"``, ``"GenuineIntel"``), ``None`` if unreadable."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return None
    return next((line.split(":", 1)[1].strip() for line in lines if line.startswith("vendor_id")), None)


def build(out: str | Path) -> Path:
    """Compiles :data:`SOURCE` into the shared library ``out`` with the system's C compiler (``$CC``, ``cc``
    or ``gcc``); raises ``RuntimeError`` naming what is missing or what the compiler said."""
    compiler = next((c for c in (os.environ.get("CC"), "cc", "gcc") if c and shutil.which(c)), None)
    if compiler is None:
        raise RuntimeError("no C compiler (set CC, or install cc or gcc)")
    out = Path(out)
    with tempfile.TemporaryDirectory(prefix="torchrl_bies_mkl_") as folder:
        source = Path(folder) / "mkl_intel_dispatch.c"
        source.write_text(SOURCE)
        done = subprocess.run([compiler, "-shared", "-fPIC", "-O2", "-o", str(out), str(source)],
                              capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{compiler} failed: {(done.stderr or done.stdout).strip()[:200]}")
    return out


def enable() -> dict:
    """Makes this process's MKL take its Intel code path if it can (see the module's text); returns
    :data:`STATE`. Called once by ``import torchrl_bies``; calling it again does nothing new."""
    if STATE["active"] or STATE["reason"] != "not tried":
        return STATE
    choice = os.environ.get(ENV_VAR, "auto")
    if choice not in CHOICES:
        raise ValueError(f"{ENV_VAR}={choice!r}: choose one of {', '.join(CHOICES)}")
    reason = None
    if choice == "off":
        reason = f"{ENV_VAR}=off"
    elif sys.platform != "linux" or platform.machine() not in ("x86_64", "AMD64"):
        reason = f"not x86-64 Linux ({sys.platform}, {platform.machine()})"
    elif cpu_vendor() != "AuthenticAMD":
        reason = f"not an AMD CPU ({cpu_vendor() or 'vendor unknown'})"
    elif "torch" in sys.modules:
        reason = "torch was imported before torchrl_bies"
    if reason is None:
        try:
            with tempfile.TemporaryDirectory(prefix="torchrl_bies_mkl_") as folder:
                ctypes.CDLL(str(build(Path(folder) / "libmkl_intel_dispatch.so")), mode=ctypes.RTLD_GLOBAL)
        except (RuntimeError, OSError) as err:
            reason = f"could not build the library: {err}"
    STATE.update(active=reason is None, reason=reason or "AMD CPU: MKL dispatches as on an Intel CPU")
    if reason is not None and cpu_vendor() == "AuthenticAMD" and choice != "off":
        log.info("MKL keeps its generic code path on this AMD CPU (%s): import torchrl_bies before torch for "
                 "MKL's Intel path (about 1.6x faster float32 training, the same bits as an Intel CPU)", reason)
    return STATE
