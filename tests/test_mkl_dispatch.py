"""torchrl_bies.mkl_dispatch: on an AMD CPU, importing the package makes torch's MKL take its Intel code path
(before torch is imported); off by the environment variable, never after torch, and recorded in machine_name."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_bies import mkl_dispatch

REPO = Path(__file__).resolve().parents[1]
PROBE = ("import {first}; import torchrl_bies, torch; from torchrl_bies.runtime import machine_name; "
         "torch.mm(torch.ones(4, 4), torch.ones(4, 4)); print('STATE', torchrl_bies.mkl_dispatch.STATE['active'], "
         "torchrl_bies.mkl_dispatch.STATE['reason'], '|', machine_name())")
MKL = "USE_MKL=ON" in __import__("torch").__config__.show()


def _probe(first: str = "os", **env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", PROBE.format(first=first)], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "PYTHONPATH": str(REPO), "MKL_VERBOSE": "1", **env})


def _banner(out: str) -> str:
    return next(line for line in out.splitlines() if line.startswith("MKL_VERBOSE oneMKL"))


amd_mkl = pytest.mark.skipif(not (mkl_dispatch.cpu_vendor() == "AuthenticAMD" and sys.platform == "linux" and MKL),
                             reason="needs an AMD CPU on Linux and a torch built with MKL")


@amd_mkl
def test_an_amd_cpu_gets_mkls_intel_path_unless_turned_off():
    on, off = _probe(), _probe(TORCHRL_BIES_MKL_DISPATCH="off")
    assert on.returncode == 0 and off.returncode == 0, on.stderr[-2000:] + off.stderr[-2000:]
    assert "STATE True" in on.stdout and on.stdout.rstrip().endswith(", MKL Intel path")
    assert "STATE False TORCHRL_BIES_MKL_DISPATCH=off" in off.stdout and "MKL Intel path" not in off.stdout
    assert _banner(on.stdout) != _banner(off.stdout)  # MKL names the code path it dispatched to
    assert "Intel(R) Architecture processors" in _banner(off.stdout)  # its generic path on a non-Intel CPU


@amd_mkl
def test_torch_imported_first_is_too_late_and_says_so():
    late = _probe(first="logging; logging.basicConfig(level='INFO'); import torch")
    assert "STATE False torch was imported before torchrl_bies" in late.stdout, late.stderr[-2000:]
    assert "import torchrl_bies before torch for MKL's Intel path" in late.stderr  # logged, at INFO
    assert "Intel(R) Architecture processors" in _banner(late.stdout)


def test_a_bad_choice_is_refused_naming_the_valid_ones():
    bad = _probe(TORCHRL_BIES_MKL_DISPATCH="yes")
    assert bad.returncode != 0 and "TORCHRL_BIES_MKL_DISPATCH='yes': choose one of auto, off" in bad.stderr


def test_without_a_compiler_nothing_is_loaded_and_the_reason_is_kept(monkeypatch):
    monkeypatch.setattr(mkl_dispatch.shutil, "which", lambda name: None)
    monkeypatch.delenv("CC", raising=False)
    with pytest.raises(RuntimeError, match="no C compiler"):
        mkl_dispatch.build("/nonexistent/lib.so")


def test_the_preload_library_builds_for_an_older_checkout(tmp_path):
    if not any(mkl_dispatch.shutil.which(c) for c in ("cc", "gcc")):
        pytest.skip("no C compiler on this machine")
    out = subprocess.run([sys.executable, str(REPO / "scripts" / "build_mkl_preload.py"), str(tmp_path / "lib.so")],
                         capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert out.returncode == 0 and (tmp_path / "lib.so").stat().st_size > 0, out.stderr[-2000:]
    assert "Warning" not in out.stderr, out.stderr[-2000:]
    nm = subprocess.run(["nm", "-D", str(tmp_path / "lib.so")], capture_output=True, text=True)
    if nm.returncode == 0:
        assert "mkl_serv_intel_cpu_true" in nm.stdout


def _first_line_importing(tree, names: tuple[str, ...]) -> int | None:
    import ast

    for node in tree.body:  # module level, in order
        if isinstance(node, ast.Import) and any(a.name.split(".")[0] in names for a in node.names):
            return node.lineno
        if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").split(".")[0] in names:
            return node.lineno
    return None


def _programs(path):
    """A file's module, and each module-level string constant that is a Python program importing torch (the code
    the benchmarks run in their subprocesses, e.g. ``benchmarks/es_stage.py``'s ``BUILD``): ``(label, tree)``."""
    import ast

    tree = ast.parse(path.read_text())
    yield str(path.relative_to(REPO)), tree
    for node in tree.body:
        value = getattr(node, "value", None)
        if isinstance(node, ast.Assign) and isinstance(value, ast.Constant) and isinstance(value.value, str):
            try:
                code = ast.parse(value.value)
            except SyntaxError:
                continue
            if _first_line_importing(code, ("torch",)) is not None:
                yield f"{path.relative_to(REPO)}:{node.targets[0].id}", code


def test_every_script_imports_torchrl_bies_before_torch():
    """The dispatch is decided when torch loads: a script (an example, a script, a benchmark or a program a
    benchmark runs) that imports torch (or torchrl, tensordict) first would run MKL's generic path on an AMD CPU
    and record the machine as such."""
    late = []
    files = [*(REPO / "examples").glob("*.py"), *(REPO / "scripts").glob("*.py"), *(REPO / "benchmarks").glob("*.py")]
    for path in sorted(files):
        for label, tree in _programs(path):
            torch_at = _first_line_importing(tree, ("torch", "torchrl", "tensordict"))
            ours_at = _first_line_importing(tree, ("torchrl_bies",))
            if torch_at is not None and (ours_at is None or ours_at > torch_at):
                late.append(f"{label}:{torch_at}")
    assert not late, f"import torchrl_bies before torch in: {', '.join(late)}"
