"""The same bits on every CPU: a small generation under other SIMD kernels and thread counts hashes the same.

Each configuration runs in its own process with the kernel switches of every library the generation could
reach: torch's ``ATEN_CPU_CAPABILITY`` and MKL's ``MKL_ENABLE_INSTRUCTIONS`` (the issue's Xeon/EPYC split came
from torch's float32 kernels), OpenBLAS's ``OPENBLAS_CORETYPE`` and numpy's ``NPY_DISABLE_CPU_FEATURES`` (the
float64 GEMM and transcendentals the exact actor certifies), and the thread count. A float64 GEMM witness
shows that the configurations really run other kernels, so the test cannot pass vacuously.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

STEPS = 800  # per level: ~1.5 s of generation; the process start (imports) costs more


def digests(root, n=STEPS) -> dict:
    """Hashes every array of the Minari files of a small hopper medium and medium-replay, and a float64 GEMM."""
    import hashlib

    import h5py
    import numpy as np

    from torchrl_bies.data.generate import generate_dataset

    digest, arrays = hashlib.sha256(), []

    def add(name, obj):  # returns None: h5py stops visiting at the first other value
        if isinstance(obj, h5py.Dataset):
            digest.update(name.encode())
            digest.update(obj[()].tobytes())
            arrays.append(name)

    for level in ("medium", "medium-replay"):
        path = generate_dataset("hopper", level, 0, n, root, workers=1, progress=False)
        with h5py.File(path / "data" / "main_data.hdf5") as f:
            f.visititems(add)
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((64, 300)), rng.standard_normal((300, 256))
    return {"data": digest.hexdigest(), "arrays": len(arrays),
            "gemm": hashlib.sha256((a @ b).tobytes()).hexdigest()}


_SCRIPT = "import json, sys; from tests.data.test_same_bits import digests; print(json.dumps(digests(sys.argv[1])))"


def _disable(keep):
    """numpy's dispatch targets above ``keep`` that this CPU has (numpy refuses to disable absent ones)."""
    return " ".join(t for t in __cpu_dispatch__ if __cpu_features__.get(t) and not keep(t))


# in processes of their own; this process (its CPU's best kernels, e.g. AVX-512 on a Xeon) is the third
CONFIGS = {
    "default": dict(ATEN_CPU_CAPABILITY="default", MKL_ENABLE_INSTRUCTIONS="SSE4_2", OPENBLAS_CORETYPE="Nehalem",
                    NPY_DISABLE_CPU_FEATURES=_disable(lambda t: False), OMP_NUM_THREADS="1"),
    "avx2": dict(ATEN_CPU_CAPABILITY="avx2", MKL_ENABLE_INSTRUCTIONS="AVX2", OPENBLAS_CORETYPE="Haswell",
                 NPY_DISABLE_CPU_FEATURES=_disable(lambda t: "512" not in t and "V4" not in t),
                 OMP_NUM_THREADS="2"),
}


def _run(name, root):
    repo = Path(__file__).resolve().parents[2]
    env = {**os.environ, **CONFIGS[name], "PYTHONPATH": os.pathsep.join([str(repo), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", _SCRIPT, str(root / name)], env=env, capture_output=True,
                         text=True, timeout=300, cwd=repo)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_generation_has_the_same_bits_under_other_kernels_and_threads(tmp_path):
    if not (__cpu_features__.get("AVX2") and __cpu_features__.get("FMA3")):
        pytest.skip("needs an AVX2 CPU to compare kernels")
    runs = {name: _run(name, tmp_path) for name in CONFIGS}
    runs["native"] = digests(tmp_path / "native")
    assert runs["default"]["gemm"] != runs["avx2"]["gemm"], "the configurations did not change the kernels"
    assert runs["native"]["arrays"] >= 2 * 6  # observations, actions, rewards, ... of every episode
    assert len({r["data"] for r in runs.values()}) == 1, runs
