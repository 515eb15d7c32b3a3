"""Our S-MDP step side by side with the field's reference rollout step (OfflineRL-Kit's MOPO dynamics).

    python benchmarks/peer.py /path/to/OfflineRL-Kit [--threads 1] [--rows 64 512 4096]

OfflineRL-Kit (https://github.com/yihaosun1124/OfflineRL-Kit, MIT) is imported from the checkout you
pass, for this benchmark only; the project never imports or copies it. One step, both sides:
a 2×64 tanh policy on the states, then the 7-member 4×200 Gaussian ensemble at hopper's sizes
(11 + 3 → 12), a random elite's sample per row, MOPO's penalty and hopper's termination.

- peer: ``policy(torch(obs)).numpy()`` then ``EnsembleDynamics.step(obs, act)`` (NumPy in and out,
  its scaler, penalty ``aleatoric``), as its MOPO rollouts do;
- ours: the policy and :class:`~torchrl_bies.envs.smdp.SMDPWorldModel` on tensors (``q`` and ``u``
  included), as :class:`~torchrl_bies.es.problem.SMDPProblem` steps.

Timings alternate ours/peer within each repeat, so machine load hits both alike; the table shows
medians of ``--repeats`` repeats of ``--steps`` steps and the ratio peer / ours. A third timing, the
*shared floor*, is the work both sides must do whatever their code: the ensemble's five batched
matmuls, bias adds and SiLUs on ``[7, rows, ·]`` (nothing else, in our step's 512-row blocks).
``peer / floor`` is the largest ratio any implementation of our step could reach at these sizes on
this machine.

Two more cells, for issue #45's before/after in one run:

- ``ours, allocating``: our step as it ran before the world model kept its buffers between steps
  (``SMDPWorldModel._work = None``: a fresh tensor for every activation; the same bits);
- ``floor, no allocation``: the shared floor writing into buffers allocated once. The floor above
  allocates each layer's output, as a plain implementation does, and on CPU the page faults of those
  fresh buffers can cost more than the bias adds and SiLUs: our step, which allocates nothing large,
  may then run under it, so ``ours / floor, no allocation`` is the stricter measure of our overhead.

Each timing is also taken as CPU time (``time.process_time``, shown with ``--cpu``): at one thread on a
machine busy with other jobs it leaves out the time the process waited for a core.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import types
from pathlib import Path

import numpy as np
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).parent))
import torchrl_bies  # noqa: F401  (first: MKL's dispatch is decided before torch loads)
import torch


from common import machine_info, write_result  # noqa: E402
from torchrl_bies.envs.smdp import SMDPWorldModel  # noqa: E402
from torchrl_bies.models.ensemble import GaussianEnsemble  # noqa: E402
from torchrl_bies.models.termination import hopper  # noqa: E402
from torchrl_bies.runtime import flush_denormals  # noqa: E402

OBS, ACT = 11, 3
WEIGHT_DECAY = (2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4)


def import_peer(path: Path):
    """OfflineRL-Kit's ensemble dynamics from a checkout (its package imports old ``gym`` for an oracle
    model we do not use: a stub module stands in for it)."""
    if not (path / "offlinerlkit").is_dir():
        raise SystemExit(f"error: {path} is not an OfflineRL-Kit checkout (no offlinerlkit/ folder)")
    for name in ("gym", "gym.envs", "gym.envs.mujoco"):
        sys.modules.setdefault(name, types.ModuleType(name))
    sys.modules["gym.envs.mujoco"].mujoco_env = types.SimpleNamespace(MujocoEnv=object)
    sys.path.insert(0, str(path))
    from offlinerlkit.dynamics.ensemble_dynamics import EnsembleDynamics
    from offlinerlkit.modules.dynamics_module import EnsembleDynamicsModel
    from offlinerlkit.utils.scaler import StandardScaler
    from offlinerlkit.utils.termination_fns import termination_fn_hopper

    model = EnsembleDynamicsModel(OBS, ACT, [200] * 4, num_ensemble=7, num_elites=5, weight_decays=list(WEIGHT_DECAY))
    scaler = StandardScaler()
    scaler.fit(np.random.default_rng(0).normal(size=(1000, OBS + ACT)))
    return EnsembleDynamics(model, torch.optim.Adam(model.parameters()), scaler, termination_fn_hopper,
                            penalty_coef=1.0, uncertainty_mode="aleatoric")


def policy_net() -> torch.nn.Module:
    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.Linear(OBS, 64), torch.nn.Tanh(), torch.nn.Linear(64, 64), torch.nn.Tanh(),
                               torch.nn.Linear(64, ACT), torch.nn.Tanh())


def states(rows: int) -> np.ndarray:
    s = np.random.default_rng(1).normal(scale=0.05, size=(rows, OBS)).astype(np.float32)
    s[:, 0] = 1.25
    return s


def _timed(fn, steps: int) -> tuple[float, float]:
    """``(wall, CPU)`` seconds per step of ``fn(steps)``."""
    t0, c0 = time.perf_counter(), time.process_time()
    fn(steps)
    return (time.perf_counter() - t0) / steps, (time.process_time() - c0) / steps


def time_ours(world, policy, s0: torch.Tensor, steps: int) -> tuple[float, float]:
    def run(steps):
        s = s0.clone()
        with torch.inference_mode():
            for _ in range(steps):
                a = policy(s)
                nxt, r, q, term, u = world(s, a)
                s = torch.where(term, s0, nxt)  # fallen rows restart: the batch stays full
    return _timed(run, steps)


def time_peer(dynamics, policy, s0: np.ndarray, steps: int) -> tuple[float, float]:
    def run(steps):
        s = s0.copy()
        with torch.no_grad():
            for _ in range(steps):
                a = policy(torch.as_tensor(s)).numpy()
                nxt, r, term, info = dynamics.step(s, a)
                s = np.where(term, s0, nxt).astype(np.float32)
    return _timed(run, steps)


_FLOOR_BUFFERS: dict = {}


def time_floor(ensemble, x: torch.Tensor, steps: int, block: int = 512, allocate: bool = True
               ) -> tuple[float, float]:
    """The ensemble trunk's matmuls, bias adds and activations alone (``x``: ``[E, rows, in]``), in blocks of
    ``block`` rows as our step runs them (one [7, 4096, 200] block is slower than eight of 512); with
    ``allocate=False`` into buffers allocated once per shape (two in turn for the hidden layers, one for the
    head)."""
    E, rows = x.shape[0], x.shape[1]
    key = (E, rows, block)
    if key not in _FLOOR_BUFFERS:
        _FLOOR_BUFFERS[key] = ([torch.empty(E, min(block, rows), ensemble.layers[0].weight.shape[-1])
                                for _ in range(2)], torch.empty(E, rows, ensemble.head.weight.shape[-1]))
    hidden, head = _FLOOR_BUFFERS[key]

    def run(steps):
        with torch.inference_mode():
            for _ in range(steps):
                for h, out in zip(x.split(block, dim=1), head.split(block, dim=1)):
                    for i, layer in enumerate(ensemble.layers):
                        buf = None if allocate else hidden[i % 2][:, :h.shape[1]]
                        h = torch.nn.functional.silu(layer(h, out=buf), inplace=True)
                    ensemble.head(h, out=None if allocate else out)
    return _timed(run, steps)


def _row(label: str, t: dict) -> str:
    """A table row from the cells' times (seconds per step)."""
    o, p, f, b, n = (t[k] for k in ("ours", "peer", "floor", "before", "floor_noalloc"))
    return (f"| {label} | {1e3 * o:.2f} | {1e3 * p:.2f} | {p / o:.2f}× | {1e3 * f:.2f} | {p / f:.2f}× | {o / f:.2f}× "
            f"| {1e3 * b:.2f} | {b / f:.2f}× | {1e3 * n:.2f} | {o / n:.2f}× |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("peer", type=Path, help="an OfflineRL-Kit checkout")
    parser.add_argument("--rows", type=int, nargs="+", default=[64, 512, 4096])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "peer.json"))
    parser.add_argument("--load", default=None, help="what else ran on the machine (recorded in the JSON)")
    parser.add_argument("--cpu", action="store_true", help="also print the ratios of CPU times")
    args = parser.parse_args()
    flush_denormals()
    torch.set_num_threads(args.threads)
    dynamics = import_peer(args.peer.resolve())
    ensemble = GaussianEnsemble(OBS, ACT, num_members=7, num_elites=5, hidden=(200,) * 4, weight_decay=WEIGHT_DECAY)
    world = SMDPWorldModel(ensemble.eval(), hopper)
    world.generator = torch.Generator().manual_seed(0)
    before = SMDPWorldModel(ensemble, hopper)  # the allocating step: the same bits, a fresh tensor per activation
    before._work = None
    before.generator = torch.Generator().manual_seed(0)
    policy = policy_net()
    np.random.seed(0)
    print(f"one S-MDP step (policy + ensemble + r, q, u, termination), {args.threads} thread(s), median of "
          f"{args.repeats} × {args.steps} steps; load average {os.getloadavg()[0]:.1f}")
    print("| rows | ours [ms] | OfflineRL-Kit [ms] | OfflineRL-Kit / ours | shared floor [ms] | OfflineRL-Kit / floor "
          "| ours / floor | ours, allocating [ms] | allocating / floor | floor, no allocation [ms] "
          "| ours / floor, no allocation |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    result = {**machine_info(torch.device("cpu")), "steps": args.steps, "repeats": args.repeats,
              "load": args.load or "", "loadavg": os.getloadavg()[0], "rows": {}}
    cells = {"ours": lambda n: time_ours(world, policy, s_t, n), "peer": lambda n: time_peer(dynamics, policy, s_np, n),
             "floor": lambda n: time_floor(ensemble, x, n),
             "before": lambda n: time_ours(before, policy, s_t, n),
             "floor_noalloc": lambda n: time_floor(ensemble, x, n, allocate=False)}
    for rows in args.rows:
        s_np = states(rows)
        s_t = torch.as_tensor(s_np)
        x = torch.randn(ensemble.num_members, rows, OBS + ACT)
        for run in cells.values():  # warm-up
            run(2)
        times = {name: [] for name in cells}
        for _ in range(args.repeats):
            for name, run in cells.items():
                times[name].append(run(args.steps))
        wall = {name: statistics.median(w for w, _ in v) for name, v in times.items()}
        cpu = {name: statistics.median(c for _, c in v) for name, v in times.items()}
        o, p, f, b, n = (wall[k] for k in ("ours", "peer", "floor", "before", "floor_noalloc"))
        print(_row(str(rows), wall), flush=True)
        if args.cpu:
            print(_row("CPU time", cpu), flush=True)
        result["rows"][rows] = {"ours_ms": 1e3 * o, "peer_ms": 1e3 * p, "ratio": p / o, "floor_ms": 1e3 * f,
                                "peer_over_floor": p / f, "ours_over_floor": o / f, "allocating_ms": 1e3 * b,
                                "allocating_over_floor": b / f, "floor_noalloc_ms": 1e3 * n,
                                "ours_over_floor_noalloc": o / n,
                                "cpu_ms": {name: 1e3 * c for name, c in cpu.items()}}
    write_result(result, args.out)


if __name__ == "__main__":
    main()
