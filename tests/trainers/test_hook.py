"""BiES through torchrl.trainers.Trainer: the hook tells the searcher, the trainer's state holds the search."""
import torch

from torchrl_bies.trainers.hook import make_es_trainer


def test_trainer_runs_bies_and_matches_plain_loop(tmp_path, make_loop):
    loop = make_loop(tmp_path / "trainer")
    trainer = make_es_trainer(loop, iterations=3, progress=False)
    trainer.train()
    assert loop.searcher.iteration == 3 and len(loop.history) == 3
    state = trainer.state_dict()
    assert state["bies"]["searcher"]["iteration"] == 3
    plain = make_loop(tmp_path / "plain")
    plain.run(3)
    assert torch.equal(plain.searcher.theta, loop.searcher.theta)
    assert [h["alpha"] for h in plain.history] == [h["alpha"] for h in loop.history]


def test_trainer_checkpoint_restores_search_state(tmp_path, make_loop):
    loop = make_loop(tmp_path / "a")
    make_es_trainer(loop, iterations=2, progress=False, save_trainer_file=tmp_path / "a" / "trainer.pt").train()
    other = make_loop(tmp_path / "b")
    trainer = make_es_trainer(other, iterations=2, progress=False)
    trainer.load_from_file(tmp_path / "a" / "trainer.pt")
    assert other.searcher.iteration == 2 and torch.equal(other.searcher.theta, loop.searcher.theta)


def test_every_iteration_is_logged_and_resume_continues(tmp_path, caplog, make_loop):
    steps = []
    loop = make_loop(tmp_path / "r", log=lambda m, step: steps.append((step, m["alpha"])))
    make_es_trainer(loop, iterations=3, progress=False).train()
    assert [s for s, _ in steps] == [1, 2, 3]
    again = make_loop(tmp_path / "r", log=lambda m, step: steps.append((step, m["alpha"])))
    with caplog.at_level("INFO", logger="torchrl_bies.trainers.loop"):
        trainer = make_es_trainer(again, iterations=5, progress=False)
        assert trainer.collected_frames == 3 * again.searcher.population_size
        trainer.train()
    assert [s for s, _ in steps] == [1, 2, 3, 4, 5]
    assert caplog.text.count("ES run resumes after iteration 3") == 1  # told once, though resume() runs twice


def test_checkpoint_of_another_config_is_refused(tmp_path, make_loop):
    import pytest

    make_loop(tmp_path / "c", config_key="aaa").run(1)
    other = make_loop(tmp_path / "c", config_key="bbb")
    for _ in range(2):  # a retry on the same loop is refused too, not taken for a fresh start
        with pytest.raises(RuntimeError, match="another configuration; pass resume=false"):
            other.run(2)
