"""The TorchRL SAC behaviour learner: snapshots, evaluation records and resume (tiny budget)."""
import json

from torchrl_bies.behavior.sac import SACConfig, train_sac


def test_sac_snapshots_and_resume(tmp_path):
    kw = dict(env="hopper", init_random_frames=200, frames_per_batch=100, utd_ratio=0.1, batch_size=32,
              hidden=(32, 32), snapshot_every=200, checkpoint_every=200, eval_episodes=1)
    index = train_sac(SACConfig(total_frames=400, **kw), tmp_path, progress=False)
    assert [s["step"] for s in index["snapshots"]] == [0, 200, 400]
    assert (tmp_path / "checkpoint.pt").is_file()
    index = train_sac(SACConfig(total_frames=600, **kw), tmp_path, progress=False)  # resumes at 400
    assert [s["step"] for s in index["snapshots"]] == [0, 200, 400, 600]
    on_disk = json.loads((tmp_path / "snapshots" / "index.json").read_text())
    assert on_disk["snapshots"] == index["snapshots"]
    assert all((tmp_path / "snapshots" / s["file"]).is_file() for s in index["snapshots"])
    assert on_disk["config"]["total_frames"] == 600
