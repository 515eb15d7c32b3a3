"""Runtime settings: the request to flush denormal floats to zero, the torch thread count a run gets."""
import pytest
import torch

from torchrl_bies.runtime import flush_denormals


def test_flush_denormals_turns_torchs_flag_on_and_says_whether_the_cpu_took_it(monkeypatch):
    """What the function controls: it asks torch to flush denormals (flag on, never off) and returns torch's
    answer, False on a CPU without the instruction; whether the CPU then flushes is the hardware's business."""
    calls = []
    for supported in (True, False):
        monkeypatch.setattr(torch, "set_flush_denormal", lambda on, answer=supported: calls.append(on) or answer)
        assert flush_denormals() is supported
    assert calls == [True, True]
    monkeypatch.undo()
    try:
        assert flush_denormals() in (True, False)  # the real call goes through
    finally:
        torch.set_flush_denormal(False)


def test_threads_auto_splits_the_cpus_between_jobs(monkeypatch):
    import torch

    from torchrl_bies.runtime import available_cpus, configure_threads

    from torchrl_bies import runtime

    before = torch.get_num_threads()
    monkeypatch.setattr(runtime, "_USER_THREADS", "")  # the process started without OMP_NUM_THREADS
    monkeypatch.setenv("OMP_NUM_THREADS", "")  # restored after the test (configure_threads exports it)
    monkeypatch.setenv("MKL_NUM_THREADS", "")
    try:
        assert configure_threads("auto", jobs=1, busy=0) == available_cpus() == torch.get_num_threads()
        assert configure_threads("auto", jobs=available_cpus() + 5) == 1 == torch.get_num_threads()
        assert configure_threads("auto", jobs=1, busy=0) == available_cpus()  # its own export is not a user choice
        monkeypatch.setattr(runtime, "_USER_THREADS", "1")  # the user's or the scheduler's choice wins
        assert configure_threads("auto", jobs=1) == 1
        assert configure_threads(3) == 3 and torch.get_num_threads() == 3
        for bad in (0, -1, "many", 1.5, True):
            with pytest.raises(ValueError, match="threads must be a positive integer or 'auto'"):
                configure_threads(bad)
    finally:
        torch.set_num_threads(before)


def test_threads_auto_leaves_the_busy_cpus_and_an_explicit_excess_is_told(monkeypatch, caplog):
    import torch

    from torchrl_bies import runtime

    before = torch.get_num_threads()
    monkeypatch.setattr(runtime, "_USER_THREADS", "")
    monkeypatch.setenv("OMP_NUM_THREADS", "")
    monkeypatch.setenv("MKL_NUM_THREADS", "")
    monkeypatch.setattr(runtime, "available_cpus", lambda: 4)
    try:
        with caplog.at_level("INFO", logger="torchrl_bies.runtime"):
            assert runtime.configure_threads("auto", busy=1.9) == 2  # two cores busy: two left
            assert "threads=auto: 2 of 4 CPUs are busy with other work: 2 thread(s)" in caplog.text
            assert runtime.configure_threads("auto", busy=3.9) == 1  # at least one
            assert runtime.configure_threads("auto", busy=0.2) == 4  # a little noise takes no core
            caplog.clear()
            assert runtime.configure_threads(4, busy=2.0) == 4  # as asked, with a warning
            assert "threads=4 oversubscribes this machine: 2 of its 4 CPUs are busy" in caplog.text
            assert "(threads=auto would take 2)" in caplog.text
            caplog.clear()
            assert runtime.configure_threads(2, busy=2.0) == 2 and "oversubscribes" not in caplog.text
    finally:
        torch.set_num_threads(before)


def test_busy_cpus_sees_a_busy_core():
    import subprocess
    import sys

    from torchrl_bies.runtime import busy_cpus

    spin = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        assert busy_cpus(0.5) >= 0.8  # the spinning process's core (and whatever else runs)
    finally:
        spin.kill()


def test_cgroup_quota_caps_the_cpus(tmp_path):
    from torchrl_bies.runtime import _cgroup_cpu_quota

    (tmp_path / "cpu.max").write_text("150000 100000\n")
    assert _cgroup_cpu_quota(tmp_path) == 1.5
    (tmp_path / "cpu.max").write_text("max 100000\n")
    assert _cgroup_cpu_quota(tmp_path) is None


def test_child_threads_sets_every_library_for_children_and_restores_the_parent(monkeypatch):
    import os
    import subprocess
    import sys

    from torchrl_bies.runtime import THREAD_VARIABLES, child_threads

    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    show = "import os; print(' '.join(os.environ.get(n, '-') for n in %r))" % (THREAD_VARIABLES,)
    with child_threads(1):
        inside = subprocess.run([sys.executable, "-c", show], capture_output=True, text=True, check=True).stdout
    assert inside.split() == ["1"] * len(THREAD_VARIABLES)
    assert os.environ["OMP_NUM_THREADS"] == "2"  # restored
    assert "OPENBLAS_NUM_THREADS" not in os.environ and "MKL_NUM_THREADS" not in os.environ  # unset again
    with pytest.raises(RuntimeError), child_threads(3):  # restored when the block raises, too
        raise RuntimeError
    assert os.environ["OMP_NUM_THREADS"] == "2" and "OPENBLAS_NUM_THREADS" not in os.environ
    for bad in (0, -1, 1.5, True, "1"):
        with pytest.raises(ValueError, match="positive integer"), child_threads(bad):
            pass
