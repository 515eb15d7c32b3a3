"""Files a run reads back never execute code, and a damaged one is refused with one line (issue #10)."""
import subprocess
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from torchrl_bies.checkpoint import CheckpointError, atomic_save, load_checkpoint

ROOT = Path(__file__).resolve().parents[2]


def _crafted(path, marker, payload):
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"config_key": "k", "searcher": payload(marker)}, path)


def test_no_unsafe_load_anywhere_in_the_code():
    out = subprocess.run(["grep", "-rn", "weights_only=False", "torchrl_bies", "examples", "benchmarks"],
                         cwd=ROOT, capture_output=True, text=True)
    assert out.stdout == "", out.stdout


def test_crafted_run_checkpoint_is_refused_unexecuted(tmp_path, payload):
    from torchrl_bies.trainers.loop import ESLoop

    marker = tmp_path / "executed"
    _crafted(tmp_path / "run" / "checkpoint.pt", marker, payload)
    loop = ESLoop(None, None, None, evaluate=None, run_dir=tmp_path / "run", score=None, config_key="k")
    with pytest.raises(CheckpointError, match="safe load refuses"):
        loop.resume()
    assert not marker.exists()


def test_crafted_smdp_partial_checkpoint_is_refused_unexecuted(tmp_path, payload):
    from torchrl_bies.models.ensemble import GaussianEnsemble
    from torchrl_bies.models.trainer import TrainConfig, fit_ensemble

    marker = tmp_path / "executed"
    _crafted(tmp_path / "partial.pt", marker, payload)
    rows = TensorDict({"observation": torch.randn(64, 3), "action": torch.randn(64, 1),
                       "next": {"observation": torch.randn(64, 3), "reward": torch.randn(64, 1)}}, [64])
    model = GaussianEnsemble(3, 1, num_members=2, num_elites=1, hidden=(8,), weight_decay=(0.0, 0.0))
    with pytest.raises(CheckpointError, match="safe load refuses.*train the S-MDP from its first epoch"):
        fit_ensemble(model, rows, TrainConfig(max_epochs=1, batch_size=16), progress=False,
                     checkpoint=tmp_path / "partial.pt")
    assert not marker.exists()


@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty"])
def test_damaged_checkpoint_gives_one_line_naming_the_file(tmp_path, damage):
    path = tmp_path / "checkpoint.pt"
    atomic_save({"theta": torch.randn(100), "config_key": "k"}, path)
    blob = path.read_bytes()
    path.write_bytes({"truncated": blob[: len(blob) // 2], "garbage": b"\x00not a zip" * 10, "empty": b""}[damage])
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(path)
    message = str(err.value)
    assert str(path) in message and "\n" not in message and "resume=false" in message


def test_checkpoint_of_another_configuration_is_refused(tmp_path):
    path = tmp_path / "checkpoint.pt"
    atomic_save({"config_key": "a"}, path)
    with pytest.raises(CheckpointError, match="another configuration"):
        load_checkpoint(path, config_key="b")


def test_atomic_save_leaves_no_temporary_file(tmp_path):
    atomic_save({"x": torch.ones(3)}, tmp_path / "sub" / "f.pt")
    assert [p.name for p in (tmp_path / "sub").iterdir()] == ["f.pt"]


def test_como_state_is_plain_tensors_and_resumes_exactly(tmp_path):
    from torchrl_bies.es.como import ComoCMAES, ComoConfig

    def run(es, n):
        for _ in range(n):
            x = es.ask()
            es.tell(-(x - 1).pow(2).sum(-1), -(x + 1).pow(2).sum(-1))

    a = ComoCMAES(torch.zeros(6), ComoConfig(num_kernels=3, sigma0=0.3, seed=2))
    run(a, 3)
    atomic_save(a.state_dict(), tmp_path / "como.pt")
    b = ComoCMAES(torch.zeros(6), ComoConfig(num_kernels=3, sigma0=0.3, seed=2))
    b.load_state_dict(load_checkpoint(tmp_path / "como.pt"))  # weights_only
    run(a, 2)
    run(b, 2)
    assert torch.equal(a.theta, b.theta) and torch.equal(a.front()["J_r"], b.front()["J_r"])
