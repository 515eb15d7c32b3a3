"""The learner's history in whole episodes (``collect_history``)."""
import numpy as np

from torchrl_bies.behavior.collect import RandomBehavior, collect_history


class _Zero:
    """A behaviour whose actions identify it."""

    name = "zero"

    def __call__(self, obs, space, rngs):
        return np.zeros((len(rngs), *space.shape), np.float32)


def test_history_plays_each_episode_to_its_end_by_the_behaviour_of_its_start():
    eps = collect_history("hopper", [(RandomBehavior(), 50), (_Zero(), 400)], seed=1, progress=False)
    lengths = [len(e["actions"]) for e in eps]
    assert sum(lengths[:-1]) < 450 <= sum(lengths)  # episodes start until the recorded frames: the last runs over
    start = 0
    for e, n in zip(eps, lengths):
        assert e["terminations"][-1] or n == 1000  # whole: terminated, or at the time limit
        assert not e["truncations"][:-1].any()
        assert (e["actions"] == 0).all() == (start >= 50)  # the segment of its first frame acts it all
        start += n


def test_history_never_cuts_a_halfcheetah_episode():
    eps = collect_history("halfcheetah", [(RandomBehavior(), 300), (_Zero(), 300)], seed=0, progress=False)
    assert [len(e["actions"]) for e in eps] == [1000]  # one episode: it started at frame 0, random
    assert eps[0]["truncations"][-1] and not (eps[0]["actions"] == 0).all()
