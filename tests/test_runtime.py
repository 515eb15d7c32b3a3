"""Runtime settings: denormal floats flushed to zero, the torch thread count a run gets."""
import pytest
import torch

from torchrl_bies.runtime import flush_denormals


def test_flush_denormals():
    tiny = torch.tensor([1e-39], dtype=torch.float32)  # below float32's smallest normal (1.18e-38)
    try:
        supported = flush_denormals()
        assert supported  # x86 (SSE3) and ARM CPUs support it
        assert (tiny * 1.0).item() == 0.0
    finally:
        torch.set_flush_denormal(False)
    assert (tiny * 1.0).item() > 0.0


def test_threads_auto_splits_the_cpus_between_jobs(monkeypatch):
    import torch

    from torchrl_bies.runtime import available_cpus, configure_threads

    from torchrl_bies import runtime

    before = torch.get_num_threads()
    monkeypatch.setattr(runtime, "_USER_THREADS", "")  # the process started without OMP_NUM_THREADS
    monkeypatch.setenv("OMP_NUM_THREADS", "")  # restored after the test (configure_threads exports it)
    monkeypatch.setenv("MKL_NUM_THREADS", "")
    try:
        assert configure_threads("auto", jobs=1) == available_cpus() == torch.get_num_threads()
        assert configure_threads("auto", jobs=available_cpus() + 5) == 1 == torch.get_num_threads()
        assert configure_threads("auto", jobs=1) == available_cpus()  # its own export is not a user choice
        monkeypatch.setattr(runtime, "_USER_THREADS", "1")  # the user's or the scheduler's choice wins
        assert configure_threads("auto", jobs=1) == 1
        assert configure_threads(3) == 3 and torch.get_num_threads() == 3
        for bad in (0, -1, "many", 1.5, True):
            with pytest.raises(ValueError, match="threads must be a positive integer or 'auto'"):
                configure_threads(bad)
    finally:
        torch.set_num_threads(before)


def test_cgroup_quota_caps_the_cpus(tmp_path):
    from torchrl_bies.runtime import _cgroup_cpu_quota

    (tmp_path / "cpu.max").write_text("150000 100000\n")
    assert _cgroup_cpu_quota(tmp_path) == 1.5
    (tmp_path / "cpu.max").write_text("max 100000\n")
    assert _cgroup_cpu_quota(tmp_path) is None
