"""Ensemble training: learns a toy system, early stopping keeps each member's best weights, elites."""
import pytest
import torch
from tensordict import TensorDict

from torchrl_bies.models.ensemble import GaussianEnsemble
from torchrl_bies.models.trainer import TrainConfig, fit_ensemble, thread_pieces


def _toy_rows(n=2000, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, 3, generator=g)
    act = torch.rand(n, 1, generator=g) * 2 - 1
    nxt = obs + 0.1 * torch.cat([act, obs[:, :1] * act, -obs[:, 2:]], -1)
    rew = (obs[:, :1] - act.pow(2))
    return TensorDict({"observation": obs, "action": act, "next": {"observation": nxt, "reward": rew}}, [n])


def _dies_after_epochs(model, monkeypatch, epochs: int) -> None:
    """``model``'s holdout evaluation "crashes" (KeyboardInterrupt) after ``epochs`` finished epochs."""
    calls = {"n": 0}
    real_mse = model.mse

    def dying_mse(x, y, chunk=8192):
        calls["n"] += 1
        if calls["n"] == epochs + 2:  # the initial evaluation + ``epochs`` done, the next epoch's crashes
            raise KeyboardInterrupt
        return real_mse(x, y, chunk)

    monkeypatch.setattr(model, "mse", dying_mse)


def _small(**kw):
    return GaussianEnsemble(3, 1, num_members=4, num_elites=2, hidden=(32, 32), weight_decay=(0.0, 0.0, 0.0), **kw)


def test_learns_toy_dynamics():
    torch.manual_seed(0)
    model = _small()
    rows = _toy_rows()
    report = fit_ensemble(model, rows, TrainConfig(max_epochs=30, max_holdout=400), progress=False)
    # targets have variance ~0.5; a learned model is far better than predicting zero
    assert max(report.holdout_mse) < 0.02, report.holdout_mse
    assert report.num_holdout == 400 and report.num_train == 1600
    assert len(report.elites) == 2 and set(report.elites) <= set(range(4))
    assert report.elites == sorted(range(4), key=lambda m: report.holdout_mse[m])[:2] or \
        sorted(report.elites) == sorted(sorted(range(4), key=lambda m: report.holdout_mse[m])[:2])


def test_early_stopping_restores_best_weights(monkeypatch):
    torch.manual_seed(0)
    model = _small()
    # scripted holdout MSE per call: initial, then epochs 1..; member 0 is best at epoch 2, others at epoch 1
    script = [torch.tensor([1.0, 1.0, 1.0, 1.0]), torch.tensor([0.8, 0.5, 0.5, 0.5]),
              torch.tensor([0.4, 0.9, 0.9, 0.9])] + [torch.tensor([0.9, 0.9, 0.9, 0.9])] * 6
    seen = []

    def scripted_mse(x, y, chunk=8192):
        seen.append([p.detach().clone() for p in model.layers[0].parameters()])
        return script[len(seen) - 1] if len(seen) <= len(script) else torch.tensor([0.9] * 4)

    monkeypatch.setattr(model, "mse", scripted_mse)
    report = fit_ensemble(model, _toy_rows(600), TrainConfig(max_holdout=100, patience=5), progress=False)
    assert report.epochs == 7 and report.stopped_by == "early_stopping"
    w, b = model.layers[0].weight, model.layers[0].bias
    torch.testing.assert_close(w[0], seen[2][0][0])  # member 0: weights after epoch 2
    torch.testing.assert_close(b[0], seen[2][1][0])
    for m in (1, 2, 3):  # the others: weights after epoch 1
        torch.testing.assert_close(w[m], seen[1][0][m])
    assert len(seen) == 9  # initial, 7 epochs, final (after the restore)
    assert not torch.equal(w[1], seen[7][0][1])  # not the last epoch's weights


def test_caps_and_bad_config():
    report = fit_ensemble(_small(), _toy_rows(600), TrainConfig(max_epochs=2, max_holdout=100), progress=False)
    assert report.epochs == 2 and report.stopped_by == "max_epochs"
    report = fit_ensemble(_small(), _toy_rows(600), TrainConfig(max_time_s=0.0, max_holdout=100), progress=False)
    assert report.epochs == 1 and report.stopped_by == "max_time"
    with pytest.raises(ValueError, match="valid choices: bootstrap, permutation"):
        TrainConfig(bootstrap="jackknife")
    with pytest.raises(ValueError, match="the holdout is empty"):
        fit_ensemble(_small(), _toy_rows(600), TrainConfig(max_holdout=0), progress=False)
    with pytest.raises(ValueError, match="too few rows"):
        fit_ensemble(_small(), _toy_rows(100), TrainConfig(), progress=False)


def test_killed_training_resumes_to_the_same_model(tmp_path, monkeypatch, caplog):
    rows = _toy_rows(800)
    cfg = TrainConfig(max_epochs=6, max_holdout=100)
    torch.manual_seed(0)
    full = _small()
    fit_ensemble(full, rows, cfg, progress=False)

    torch.manual_seed(0)
    killed = _small()
    ckpt = tmp_path / "partial.pt"
    _dies_after_epochs(killed, monkeypatch, 3)
    with pytest.raises(KeyboardInterrupt):
        fit_ensemble(killed, rows, cfg, progress=False, checkpoint=ckpt)
    assert ckpt.is_file()
    torch.manual_seed(0)
    resumed = _small()
    with caplog.at_level("INFO", logger="torchrl_bies.models.trainer"):
        report = fit_ensemble(resumed, rows, cfg, progress=False, checkpoint=ckpt)
    assert report.epochs == 6 and not ckpt.exists()
    assert "resumes after epoch 3" in caplog.text  # the user is told the run continues
    for (k, v), (_, w) in zip(full.state_dict().items(), resumed.state_dict().items()):
        torch.testing.assert_close(v, w, msg=k)


def test_a_resume_at_another_thread_count_is_recorded_per_piece(tmp_path, monkeypatch):
    """A training killed at one thread count and resumed at another says how each piece ran (the
    process that finishes knows only its own count); the pieces' seconds add up to the training's."""
    rows, cfg, ckpt = _toy_rows(800), TrainConfig(max_epochs=5, max_holdout=100), tmp_path / "partial.pt"
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        killed = _small()
        _dies_after_epochs(killed, monkeypatch, 2)
        with pytest.raises(KeyboardInterrupt):
            fit_ensemble(killed, rows, cfg, progress=False, checkpoint=ckpt)
        torch.set_num_threads(2)
        report = fit_ensemble(_small(), rows, cfg, progress=False, checkpoint=ckpt)
    finally:
        torch.set_num_threads(before)
    pieces, time_s = thread_pieces(report.history), [h["time_s"] for h in report.history]
    assert [(p["epochs"], p["threads"]) for p in pieces] == [([1, 2], 1), ([3, 5], 2)]
    assert time_s == sorted(time_s) and time_s[-1] <= report.wall_time_s  # summed over the kill and resume
    assert pieces[0]["seconds"] == pytest.approx(time_s[1]) and pieces[0]["seconds"] > 0
    assert pieces[1]["seconds"] == pytest.approx(time_s[4] - time_s[1]) and pieces[1]["seconds"] > 0
    old = [{k: v for k, v in h.items() if k != "threads"} for h in report.history[:2]] + report.history[2:]
    assert thread_pieces(old) == [{**pieces[0], "threads": None}, pieces[1]]  # a checkpoint from before threads


def test_episode_holdout_holds_out_whole_episodes_and_reports_them():
    rows = _toy_rows(n=2000)
    rows["episode"] = torch.arange(2000) // 100  # 20 episodes of 100 rows
    report = fit_ensemble(_small(), rows, TrainConfig(max_epochs=1, max_holdout=450, holdout_unit="episodes"),
                          progress=False)
    assert len(report.holdout_episodes) == 4 and report.num_holdout == 400  # whole episodes, at most the cap
    assert report.num_train == 1600
    again = fit_ensemble(_small(), rows, TrainConfig(max_epochs=1, max_holdout=450, holdout_unit="episodes"),
                         progress=False)
    assert again.holdout_episodes == report.holdout_episodes  # seeded
    with pytest.raises(ValueError, match="needs an 'episode' entry"):
        fit_ensemble(_small(), _toy_rows(), TrainConfig(max_epochs=1, holdout_unit="episodes"), progress=False)
    with pytest.raises(ValueError, match="valid choices: rows, episodes"):
        TrainConfig(holdout_unit="trajectories")


def test_row_holdout_is_the_split_it_always_was():
    """``holdout_unit="rows"`` draws as the default and leaves the cache key as before the option existed
    (cached and shipped S-MDPs stay valid); ``episodes`` is a new key."""
    import hashlib
    import json

    from torchrl_bies.data.offline import OfflineData
    from torchrl_bies.models.cache import ensemble_cache_key
    from torchrl_bies.models.ensemble import EnsembleConfig

    torch.manual_seed(0)
    a = fit_ensemble(_small(), _toy_rows(), TrainConfig(max_epochs=1), progress=False)
    torch.manual_seed(0)
    b = fit_ensemble(_small(), _toy_rows(), TrainConfig(max_epochs=1, holdout_unit="rows"), progress=False)
    assert a.holdout_mse == b.holdout_mse and a.holdout_episodes is None
    data = OfflineData(buffer=range(1000), stats=None, env="hopper", level="medium", source="generated",
                       dataset_id="x/hopper/y-v0", dropped={}, fingerprint="f")
    rows_key = ensemble_cache_key(data, EnsembleConfig(), TrainConfig(holdout_unit="rows"))
    assert "holdout_unit" not in json.loads(rows_key)["train"]
    # the key of the defaults, frozen: a change here renames (and retrains) every cached S-MDP
    assert hashlib.sha1(rows_key.encode()).hexdigest()[:16] == FROZEN_DEFAULT_KEY
    episodes_key = ensemble_cache_key(data, EnsembleConfig(), TrainConfig(holdout_unit="episodes"))
    assert json.loads(episodes_key)["train"]["holdout_unit"] == "episodes"


FROZEN_DEFAULT_KEY = "c67ecd5a679abb8d"  # computed with the code from before holdout_unit existed (0854ffb)


def test_episode_holdout_skips_an_episode_that_would_overflow_and_keeps_enough_to_train():
    rows = _toy_rows(n=2000)
    rows["episode"] = torch.cat([torch.zeros(1900), torch.ones(50), torch.full((50,), 2.0)]).long()
    report = fit_ensemble(_small(), rows, TrainConfig(max_epochs=1, max_holdout=400, batch_size=64,
                                                     holdout_unit="episodes"), progress=False)
    assert report.holdout_episodes == [1, 2] and report.num_holdout == 100  # the 1900-row episode never fits
    rows["episode"] = torch.cat([torch.zeros(1000), torch.ones(1000)]).long()
    with pytest.raises(ValueError, match="too few rows to train"):  # 1000 held out (the shortest), 1000 < batch
        fit_ensemble(_small(), rows, TrainConfig(max_epochs=1, max_holdout=400, batch_size=1024,
                                                 holdout_unit="episodes"), progress=False)


def test_cosine_schedule_decays_over_the_budget_and_resumes_exactly(tmp_path, monkeypatch):
    """``lr_schedule="cosine"`` sets every step's learning rate from its index (first ``lr``, last ~``lr_min``);
    a killed run resumes to the model of an uninterrupted one, as with a constant rate."""
    rows = _toy_rows(800)
    cfg = TrainConfig(max_epochs=4, max_holdout=100, lr=3e-3, lr_schedule="cosine", lr_min=1e-5, fused_adam=True)
    seen = []
    real_step = torch.optim.Adam.step

    def recording_step(self, *a, **kw):
        seen.append(self.param_groups[0]["lr"])
        return real_step(self, *a, **kw)

    monkeypatch.setattr(torch.optim.Adam, "step", recording_step)
    torch.manual_seed(0)
    full = _small()
    fit_ensemble(full, rows, cfg, progress=False)
    steps = 4 * -(-700 // 256)
    assert len(seen) == steps and seen[0] == pytest.approx(3e-3)
    assert all(a > b for a, b in zip(seen, seen[1:]))  # strictly decreasing
    assert seen[-1] == pytest.approx(cfg.lr_at(steps - 1, steps)) and seen[-1] < 1e-4

    torch.manual_seed(0)
    killed = _small()
    ckpt = tmp_path / "partial.pt"
    _dies_after_epochs(killed, monkeypatch, 2)
    with pytest.raises(KeyboardInterrupt):
        fit_ensemble(killed, rows, cfg, progress=False, checkpoint=ckpt)
    torch.manual_seed(0)
    resumed = _small()
    fit_ensemble(resumed, rows, cfg, progress=False, checkpoint=ckpt)
    for (k, v), (_, w) in zip(full.state_dict().items(), resumed.state_dict().items()):
        torch.testing.assert_close(v, w, msg=k)


def test_fused_adam_is_the_same_update():
    """``fused_adam`` changes kernels, not the optimiser: a few epochs end at the same weights (to rounding)."""
    rows = _toy_rows(800)
    models = []
    for fused in (False, True):
        torch.manual_seed(0)
        models.append(_small())
        fit_ensemble(models[-1], rows, TrainConfig(max_epochs=3, max_holdout=100, fused_adam=fused), progress=False)
    for (k, v), (_, w) in zip(models[0].state_dict().items(), models[1].state_dict().items()):
        torch.testing.assert_close(v, w, rtol=1e-4, atol=1e-5, msg=k)


def test_bad_schedule_is_refused_with_the_valid_choices():
    with pytest.raises(ValueError, match="valid choices: constant, cosine"):
        TrainConfig(lr_schedule="linear")
    with pytest.raises(ValueError, match="set max_epochs or max_gradient_steps"):
        TrainConfig(lr_schedule="cosine")


@pytest.mark.parametrize("step", ["autograd", "fused"])
def test_a_snapshot_is_the_shorter_run_bit_for_bit(step):
    """The ensemble a snapshot at epoch 2 of a 5-epoch training hands over is the one a 2-epoch training
    returns: the same weights, elites and holdout MSE, exactly (issue #45, item 3: a shorter recipe costs no
    training of its own)."""
    rows = _toy_rows(800)
    cfg = TrainConfig(max_epochs=2, max_holdout=100, patience=99, step=step)
    torch.manual_seed(0)
    short = _small()
    short_report = fit_ensemble(short, rows, cfg, progress=False)
    torch.manual_seed(0)
    long, snaps = _small(), {}
    long_report = fit_ensemble(long, rows, TrainConfig(max_epochs=5, max_holdout=100, patience=99, step=step),
                               progress=False, snapshot_epochs=[2, 4],
                               on_snapshot=lambda m, r: snaps.update({r.epochs: (m, r)}))
    assert sorted(snaps) == [2, 4] and long_report.epochs == 5
    snap, report = snaps[2]
    for (k, v), (k2, w) in zip(short.state_dict().items(), snap.state_dict().items()):
        assert k == k2 and torch.equal(v, w), k
    assert report.holdout_mse == short_report.holdout_mse and report.elites == short_report.elites
    assert report.stopped_by == "max_epochs" and len(report.history) == 2
    assert not torch.equal(snaps[4][0].layers[0].weight, long.layers[0].weight)  # a copy, not the live model
    assert [h["holdout_mse"] for h in report.history] == [h["holdout_mse"] for h in short_report.history]


def test_snapshots_at_or_after_an_early_stop_are_the_final_ensemble_and_bad_caps_are_refused(monkeypatch):
    torch.manual_seed(0)
    model = _small()
    flat = iter([torch.tensor([1.0] * 4)] + [torch.tensor([0.5] * 4)] + [torch.tensor([0.9] * 4)] * 20)
    monkeypatch.setattr(model, "mse", lambda x, y, chunk=8192: next(flat))
    snaps = {}
    report = fit_ensemble(model, _toy_rows(600), TrainConfig(max_epochs=20, max_holdout=100, patience=2),
                          progress=False, snapshot_epochs=[3, 10],
                          on_snapshot=lambda m, r: snaps.setdefault(3, []).append(r))
    assert report.stopped_by == "early_stopping" and report.epochs == 3  # improved at 1, then 2 epochs without
    assert [r.stopped_by for r in snaps[3]] == ["early_stopping"] * 2  # epoch 3 and epoch 10: both stop at 3
    rows = _toy_rows(600)
    with pytest.raises(ValueError, match="shorter than the training's 4 epochs"):
        fit_ensemble(_small(), rows, TrainConfig(max_epochs=4, max_holdout=100), progress=False,
                     snapshot_epochs=[4], on_snapshot=print)
    with pytest.raises(ValueError, match="lr_schedule='constant'"):
        fit_ensemble(_small(), rows, TrainConfig(max_epochs=4, max_holdout=100, lr_schedule="cosine"),
                     progress=False, snapshot_epochs=[2], on_snapshot=print)
    with pytest.raises(ValueError, match="needs on_snapshot"):
        fit_ensemble(_small(), rows, TrainConfig(max_epochs=4, max_holdout=100), progress=False, snapshot_epochs=[2])


def test_a_resumed_training_takes_the_snapshots_after_its_checkpoint_and_says_which_it_missed(tmp_path, monkeypatch,
                                                                                               caplog):
    rows, ckpt = _toy_rows(800), tmp_path / "partial.pt"
    cfg = TrainConfig(max_epochs=5, max_holdout=100, patience=99)
    killed = _small()
    _dies_after_epochs(killed, monkeypatch, 3)
    with pytest.raises(KeyboardInterrupt):
        fit_ensemble(killed, rows, cfg, progress=False, checkpoint=ckpt, snapshot_epochs=[2, 4],
                     on_snapshot=lambda m, r: None)
    snaps = []
    with caplog.at_level("INFO", logger="torchrl_bies.models.trainer"):
        fit_ensemble(_small(), rows, cfg, progress=False, checkpoint=ckpt, snapshot_epochs=[2, 4],
                     on_snapshot=lambda m, r: snaps.append(r.epochs))
    assert snaps == [4] and "no snapshot at epoch 2 in this process: the training resumed after epoch 3" in caplog.text


def test_a_kill_while_a_snapshot_is_handed_over_redoes_that_epoch_and_hands_it_over_again(tmp_path):
    rows, ckpt = _toy_rows(800), tmp_path / "partial.pt"
    cfg = TrainConfig(max_epochs=4, max_holdout=100, patience=99)

    def dies(model, report):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        fit_ensemble(_small(), rows, cfg, progress=False, checkpoint=ckpt, snapshot_epochs=[2], on_snapshot=dies)
    snaps = []
    report = fit_ensemble(_small(), rows, cfg, progress=False, checkpoint=ckpt, snapshot_epochs=[2],
                          on_snapshot=lambda m, r: snaps.append(r.epochs))
    assert snaps == [2] and report.epochs == 4  # the checkpoint was epoch 1's, so epoch 2 ran again
