"""Evaluating a population of policies in the S-MDP: J^r, J^q (and J with MOPO's penalty) per candidate.

All ``P = 2N`` candidates × ``M`` start states step together: one batched
policy forward (population × starts) and one ensemble forward per time step.
Antithetic pairs share their start states (candidate k and k + N start from
the same M states, drawn from ρ₀).

Per candidate, averaged over its M starts, over the steps before termination
(the terminating transition counts):

- ``J_r = Σ_t r̂_t`` (model return);
- ``J_q = (1/H) Σ_t q_t`` (``q_average="horizon"``, the paper) or the mean over
  live steps (``q_average="alive"``);
- ``J_pen = Σ_t (r̂_t − λ u_t)`` (single-objective ES with penalty, Eq. 2);
- ``length``: live steps.

A candidate with a diverged rollout (a live step with ``q = −inf``, see
:class:`~torchrl_bies.envs.smdp.SMDPWorldModel`) gets ``−inf`` on every objective:
it ranks worst on each, never best; ``diverged`` counts such rows per candidate.

For a rollout that terminates after L < H live steps, ``q_average="horizon"`` divides
its Σq by H: the missing H − L terms count as q = 0, the best value, so falling
early improves J^q. ``"alive"`` divides by L (Algorithm 2's mean, over the steps the
rollout has).

Two paths compute the same numbers for one evaluation: a fused loop over the
S-MDP transition (``rollout="fused"``, stops once every row has terminated)
and TorchRL's ``SMDPEnv.rollout`` (``rollout="env"``, which keeps stepping and
resets terminated rows). Resets draw from the env's start-state generator, so
they never shift the transition noise; but the fused path's early stop leaves
the transition generator at another state afterwards, so later iterations of
the two paths differ in ``next_state="sample"`` mode.

Example:
    >>> problem = SMDPProblem(env, PolicyPopulation(policy), horizon=100, num_starts=4)  # doctest: +SKIP
    >>> out = problem.evaluate(es.ask())  # doctest: +SKIP
    >>> out["J_r"].shape  # doctest: +SKIP
    torch.Size([64])
"""
from __future__ import annotations

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from torchrl_bies.envs.smdp import SMDPEnv
from torchrl_bies.policies.mlp import PolicyPopulation

__all__ = ["SMDPProblem", "ROLLOUT_MODES", "Q_AVERAGES"]

ROLLOUT_MODES = ("fused", "env")
Q_AVERAGES = ("horizon", "alive")


class _PopulationActor(torch.nn.Module):
    """``observation [P*M, obs] -> action [P*M, act]`` for a fixed population (TorchRL policy)."""

    def __init__(self, population: PolicyPopulation, theta: torch.Tensor, num_starts: int):
        super().__init__()
        self.population, self.theta, self.num_starts = population, theta, num_starts

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        P = self.theta.shape[0]
        return self.population(self.theta, obs.reshape(P, self.num_starts, -1)).reshape(P * self.num_starts, -1)


class SMDPProblem:
    """The BiES objectives of a population, from rollouts in an :class:`SMDPEnv`.

    Args:
        env: the S-MDP (its batch size is ignored: the problem brings its own).
        population: the policy architecture's population view.
        horizon: H, steps per rollout.
        num_starts: M start states per candidate.
        q_average: ``horizon`` (paper) or ``alive``.
        penalty_lambda: λ of ``J_pen``.
        rollout: ``fused`` (default) or ``env``.
        compile: ``torch.compile`` the fused step (policy population + S-MDP transition). Measured
            ~17 % faster per step on 2 CPU cores after a 10–20 s compile (docs/performance.md); it may
            draw random numbers differently from eager mode.
        compact: in the fused path, run the ensemble only on the rows still alive (the set is
            refreshed every 16 steps, at the loop's one host sync). Terminated rows cost nothing
            after that; every row's random draws are unchanged, so the objectives are those of the
            full computation (up to float rounding). Off with ``compile``.
    """

    def __init__(self, env: SMDPEnv, population: PolicyPopulation, horizon: int = 1000, num_starts: int = 4,
                 q_average: str = "horizon", penalty_lambda: float = 1.0, rollout: str = "fused",
                 compile: bool = False, compact: bool = True):
        if q_average not in Q_AVERAGES:
            raise ValueError(f"unknown q_average {q_average!r}; valid choices: {', '.join(Q_AVERAGES)}")
        if rollout not in ROLLOUT_MODES:
            raise ValueError(f"unknown rollout {rollout!r}; valid choices: {', '.join(ROLLOUT_MODES)}")
        self.env, self.population = env, population
        self.horizon, self.num_starts = horizon, num_starts
        self.q_average, self.penalty_lambda, self.rollout = q_average, penalty_lambda, rollout
        self.compile = compile
        self.compact = compact and not compile  # row subsets would recompile the graph at every size
        self._step = torch.compile(self._step_eager) if compile else self._step_eager

    def _step_eager(self, theta: torch.Tensor, s: torch.Tensor, rows: torch.Tensor | None = None):
        """One fused step for ``[P, M, obs]`` states: population actions (every row: they cost ~1 % of
        the ensemble), then the S-MDP transition of ``rows`` (all rows if ``None``)."""
        P, M, obs_dim = s.shape
        a = self.population(theta, s).reshape(P * M, -1)
        s = s.reshape(P * M, obs_dim)
        # a world model that never terminates is never asked for a subset (``rows``)
        return self.env.world(s, a) if rows is None else self.env.world(s, a, rows)

    def start_states(self, num_pairs: int) -> torch.Tensor:
        """``[2N, M, obs]``: M states from ρ₀ per pair, shared by the pair's two candidates."""
        starts = self.env.sample_start_states(num_pairs, self.num_starts)
        return torch.cat([starts, starts])

    @torch.inference_mode()
    def evaluate(self, candidates: torch.Tensor, starts: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Objectives of ``candidates [P, d]`` (P even: antithetic pairs ``k`` and ``k + P/2``)."""
        P = candidates.shape[0]
        candidates = candidates.to(self.env.device)
        if starts is None:
            starts = self.start_states(P // 2)
        if self.rollout == "fused":
            r, q, u, alive = self._fused(candidates, starts)
        else:
            r, q, u, alive = self._env_rollout(candidates, starts)
        M, H = self.num_starts, self.horizon
        live = alive.bool()
        length = alive.sum(-1)

        def live_sum(x):  # where, not a product: whatever a dead row holds never leaks in
            return torch.where(live, x, torch.zeros_like(x)).sum(-1)

        j_r = live_sum(r)
        q_sum = live_sum(q)
        j_q = q_sum / H if self.q_average == "horizon" else q_sum / length.clamp_min(1)
        j_pen = live_sum(r - self.penalty_lambda * u)

        def per_candidate(x):
            return x.reshape(P, M).mean(-1)

        diverged = (live & torch.isneginf(q)).any(-1).reshape(P, M).sum(-1).float()  # rows per candidate
        worst = torch.full_like(diverged, -float("inf"))
        bad = diverged > 0
        return {"J_r": torch.where(bad, worst, per_candidate(j_r)), "J_q": torch.where(bad, worst, per_candidate(j_q)),
                "J_pen": torch.where(bad, worst, per_candidate(j_pen)), "length": per_candidate(length.float()),
                "diverged": diverged}

    def _fused(self, theta, starts):
        P, M, _ = starts.shape
        s = starts.reshape(P * M, -1)
        alive = torch.ones(P * M, dtype=torch.bool, device=s.device)
        rows = None
        rs, qs, us, alives = [], [], [], []
        for t in range(self.horizon):
            out = self._step(theta, s.reshape(P, M, -1), rows)
            nxt, r, q, term, u = out
            rs.append(r.squeeze(-1)); qs.append(q.squeeze(-1)); us.append(u.squeeze(-1))
            alives.append(alive)
            alive = alive & ~term.squeeze(-1)
            if t % 16 == 15:  # a host sync: only every 16 steps
                if not alive.any():
                    break
                if self.compact:  # from now on the ensemble only runs on the rows still alive
                    rows = None if alive.all() else alive.nonzero().squeeze(-1)
            s = torch.where(alive.unsqueeze(-1), nxt, s)  # terminated rows stay where they fell
        pad = self.horizon - len(rs)
        stack = [torch.stack(x, -1) for x in (rs, qs, us, alives)]
        if pad:
            stack = [torch.nn.functional.pad(x, (0, pad)) for x in stack]
        return stack[0], stack[1], stack[2], stack[3].float()

    def _env_rollout(self, theta, starts):
        P, M, _ = starts.shape
        actor = TensorDictModule(_PopulationActor(self.population, theta, M), in_keys=["observation"],
                                 out_keys=["action"])
        td0 = self.env.reset(TensorDict(start_state=starts.reshape(P * M, -1), batch_size=[P * M],
                                        device=self.env.device))
        td = self.env.rollout(self.horizon, actor, tensordict=td0, auto_reset=False, break_when_any_done=False)
        nxt = td["next"]
        done = nxt["done"].squeeze(-1)
        # alive at step t: no termination strictly before t
        before = torch.cumsum(done.float(), -1) - done.float()
        alive = (before == 0).float()
        u = nxt[self.env.u_key].squeeze(-1) if self.env.penalty else torch.zeros_like(alive)
        return nxt["reward"].squeeze(-1), nxt[self.env.q_key].squeeze(-1), u, alive

    def state_dict(self) -> dict:
        return {"env_rng": self.env.rng_state()}

    def load_state_dict(self, state: dict) -> None:
        self.env.set_rng_state(state["env_rng"])
