"""Termination functions agree with the real simulator's ``terminated`` flag."""
import pytest
import torch

from torchrl_bies.data import load_offline_data
from torchrl_bies.models.termination import get_termination_fn, halfcheetah, hopper


@pytest.mark.parametrize("env", ["hopper", "walker2d", "halfcheetah"])
def test_agrees_with_simulator(env, root):
    data = load_offline_data(env, "random", num_steps=4000, root=root, progress=False)
    td = data.data[:]
    pred = get_termination_fn(env)(td["observation"], td["action"], td["next", "observation"])
    real = td["next", "terminated"]
    assert pred.shape == real.shape
    agreement = (pred == real).float().mean().item()
    assert agreement >= 0.999, agreement
    if env != "halfcheetah":
        assert real.sum() > 50  # random policies fall often: the check is exercised


def test_batch_shapes_and_nonfinite():
    nxt = torch.zeros(2, 3, 11)
    nxt[..., 0] = 1.25
    nxt[1, 2, 3] = float("nan")
    assert hopper(None, None, nxt).shape == (2, 3, 1)
    assert hopper(None, None, nxt).squeeze(-1).tolist() == [[False] * 3, [False, False, True]]
    assert halfcheetah(None, None, torch.full((2, 17), float("inf"))).all()
    big = nxt[0, :1].clone()
    big[0, 7] = 150.0  # outside the healthy state range (the np.abs(x < 100) bug would miss it)
    assert hopper(None, None, big).item()


@pytest.mark.parametrize("env", ["hopper", "walker2d"])
def test_health_ranges_are_open_at_both_ends(env):
    """Gymnasium's healthy ranges are open intervals: a row exactly on a bound falls, one just inside stands
    (``|x| < c`` in the code is ``-c < x < c``; NaN is never healthy)."""
    from torchrl_bies.models.termination import walker2d

    fn, dim = (hopper, 11) if env == "hopper" else (walker2d, 17)
    ok = torch.zeros(dim)
    ok[0] = 1.25
    bounds = [(1, 0.2), (3, 100.0)] if env == "hopper" else [(1, 1.0)]
    rows, want = [], []
    for i, c in bounds:
        for value, falls in ((c, True), (-c, True), (torch.nextafter(torch.tensor(c), torch.tensor(0.0)).item(), False),
                             (-torch.nextafter(torch.tensor(c), torch.tensor(0.0)).item(), False), (-0.0, False),
                             (float("nan"), True)):
            row = ok.clone()
            row[i] = value
            rows.append(row)
            want.append(falls)
    assert fn(None, None, torch.stack(rows)).squeeze(-1).tolist() == want
