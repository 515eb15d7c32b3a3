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
they never shift the transition noise, and the fused path draws all ``H`` steps'
noise before it steps (in step order, as the env path draws it), so its early stop
leaves the generator where the env path leaves it: later iterations agree too.

The fused path runs the candidates as ``workers`` blocks, each on its own thread at one torch
thread (the rollouts of a BiES iteration are independent; the blocks are the parallelism a
2-core machine gets, where torch's own intra-op threads gain ~1.2× on these sizes). Each block
computes its rows as whole tiles of :data:`TILE` rows (padding with a copy of a row where
needed), and a row in a batch of whole tiles gets the same bits whatever rows are beside it (the
matmul kernels treat every row of a full tile alike; tested on the machine the tests run on), so
the objectives are the same bits for any number of workers, with or without the compaction below.

Common random numbers (``crn``, fused path): with ``"pairs"`` the two candidates of an
antithetic pair also share the transition draws (the elite picked and the Gaussian noise of
every step), so ``J_{k,+} − J_{k,−}`` holds no model-sampling noise: identical candidates get
identical objectives. ``"population"`` gives every candidate the same start states and draws.
``"none"`` (default) draws per row, as before.

Member-wise returns: :meth:`member_returns` rolls each candidate out in each elite member's own
MDP (that member's Gaussian drives every step, with the same noise for every member), the
spread that shows a policy exploiting one member. With ``lcb_k`` set, :meth:`evaluate` scores
every candidate that way and adds ``J_r_lcb = mean_i J^r_i − k · std_i J^r_i`` (a pessimistic
model return) and ``J_r`` becomes the mean over members.

θ's diagnostics (:meth:`evaluate_theta`, read every iteration by the loop, which runs them beside the next
population's rollout where it can: :meth:`evaluate_with_theta`): with
``diag_starts`` set, θ is scored from that many start states with draws that are the same at
every call (a fixed generator), so the iteration-to-iteration change of θ's model score and
disagreement is θ's, not the sampling's; member-wise returns of θ come with it. Without it, θ
gets the population's estimator: one rollout from each of ``num_starts`` fresh start states.

Example:
    >>> problem = SMDPProblem(env, PolicyPopulation(policy), horizon=100, num_starts=4)  # doctest: +SKIP
    >>> out = problem.evaluate(es.ask())  # doctest: +SKIP
    >>> out["J_r"].shape  # doctest: +SKIP
    torch.Size([64])
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from torchrl_bies.envs.smdp import SMDPEnv, SMDPWorldModel
from torchrl_bies.policies.mlp import PolicyPopulation
from torchrl_bies.runtime import intra_op_threads

__all__ = ["SMDPProblem", "ROLLOUT_MODES", "Q_AVERAGES", "CRN_MODES", "TILE", "tiled_rows", "tiles_are_independent",
           "regrouping_is_exact", "lower_confidence_bound"]

ROLLOUT_MODES = ("fused", "env")
Q_AVERAGES = ("horizon", "alive")
CRN_MODES = ("none", "pairs", "population")


#: rows per tile: in a batch of whole tiles, a row's transition is the same bits whatever the other rows
#: are (the ensemble's matmul kernels treat every row of a full tile alike; ``tests/es/test_problem.py``
#: checks it on the machine it runs on), so neither compaction nor the blocks change a result
TILE = 8


def tiled_rows(total: int, rows: torch.Tensor | None = None, device=None) -> tuple[torch.Tensor, int] | None:
    """The rows of a batch of ``total`` to compute (``rows``, default all), padded to whole tiles of
    :data:`TILE` rows with copies of the first: ``(indices, n)``, the first ``n`` the rows themselves; ``None`` when that
    is every row of a batch of whole tiles (no gather needed).

    Example:
        >>> tiled_rows(16) is None, tiled_rows(16, torch.tensor([3, 5, 6]))
        (True, (tensor([3, 5, 6, 3, 3, 3, 3, 3]), 3))
        >>> tiled_rows(6)
        (tensor([0, 1, 2, 3, 4, 5, 0, 0]), 6)
    """
    if rows is None:
        if total % TILE == 0:
            return None
        rows = torch.arange(total, device=device)
    n = rows.numel()
    if n == total and total % TILE == 0:
        return None
    return torch.cat([rows, rows[:1].expand(-n % TILE)]), n


@torch.inference_mode()
def tiles_are_independent(ensemble, states: torch.Tensor, tiles: int = 33) -> bool:
    """Whether ``ensemble`` gives a tile of :data:`TILE` rows the same bits alone and at either end of a batch of
    ``tiles`` tiles, on this machine's kernels: what running θ's rows beside the population's rests on. It
    holds for the project's ensembles on the CPUs tested (``tests/es/test_problem.py``); MKL's small-matrix
    kernels can break it for layers a few units wide.

    Example:
        >>> from torchrl_bies.models.ensemble import GaussianEnsemble
        >>> tiles_are_independent(GaussianEnsemble(11, 3, num_members=3, num_elites=2), torch.zeros(5, 11))
        True
    """
    gen = torch.Generator(device=states.device).manual_seed(0)
    rows = tiles * TILE
    obs = states[torch.randint(states.shape[0], (rows,), device=states.device, generator=gen)]
    obs = obs + 0.01 * torch.randn(obs.shape, device=states.device, generator=gen)
    action = torch.rand(rows, ensemble.act_dim, device=states.device, generator=gen) * 2 - 1
    full = ensemble.head_output(obs, action)
    return all(torch.equal(full[:, span], ensemble.head_output(obs[span], action[span]))
               for span in (slice(0, TILE), slice(rows - TILE, rows)))


@torch.inference_mode()
def regrouping_is_exact(population: PolicyPopulation, states: torch.Tensor, num_starts: int,
                        rows: list[int], candidates: int = 65) -> bool:
    """Whether the policy acts on θ's rows with the same bits when :meth:`SMDPProblem.evaluate_with_theta` runs
    them as candidates of ``num_starts`` rows: for ``1`` in ``rows``, θ as one more candidate beside
    ``candidates − 1`` others (``[1, M]`` alone against the last of ``[P, M]``); for ``n`` rows of θ's own
    (``diag_starts`` and its member rows), ``[1, n]`` against ``[n / M, M]``. The kernels a shape gets, not the
    values, decide it, so one draw of random parameters and states checks it.

    Example:
        >>> from torchrl_bies.policies.mlp import MLPPolicy
        >>> regrouping_is_exact(PolicyPopulation(MLPPolicy(11, 3, hidden=(64, 64))), torch.zeros(5, 11), 4, [1, 8])
        True
    """
    gen = torch.Generator(device=states.device).manual_seed(0)
    d = population.policy.num_parameters
    theta = 0.3 * torch.randn(candidates, d, device=states.device, generator=gen)
    M = num_starts
    for n in rows:
        n = M if n == 1 else n
        idx = torch.randint(states.shape[0], (n,), device=states.device, generator=gen)
        s = states[idx] + 0.01 * torch.randn(n, states.shape[1], device=states.device, generator=gen)
        alone = population(theta[-1:], s.unsqueeze(0))[0]
        if n == M:
            others = states[torch.randint(states.shape[0], ((candidates - 1) * M,), device=states.device,
                                          generator=gen)].reshape(candidates - 1, M, -1)
            beside = population(theta, torch.cat([others, s.unsqueeze(0)]))[-1]
        else:
            beside = population(theta[-1:].expand(n // M, d), s.reshape(n // M, M, -1)).reshape(n, -1)
        if not torch.equal(alone, beside):
            return False
    return True


def lower_confidence_bound(j_members: torch.Tensor, k: float) -> torch.Tensor:
    """``mean − k · std`` over the last dimension (members; population std, ``unbiased=False``); a
    ``−inf`` member return (a diverged rollout) makes the bound ``−inf``.

    Example:
        >>> lower_confidence_bound(torch.tensor([[1.0, 2.0, 3.0]]), 1.0)  # mean 2, std √(2/3)
        tensor([1.1835])
    """
    bad = torch.isneginf(j_members).any(-1)
    finite = torch.where(torch.isneginf(j_members), torch.zeros_like(j_members), j_members)
    lcb = finite.mean(-1) - k * finite.std(-1, unbiased=False)
    return torch.where(bad, torch.full_like(lcb, -float("inf")), lcb)


def _plain_world_model(world: torch.nn.Module) -> bool:
    """Whether calling ``world`` is exactly :meth:`SMDPWorldModel.forward`: no subclass override, no forward
    patched on the instance, no module or global forward hooks."""
    from torch.nn.modules import module as nn_module

    return (isinstance(world, SMDPWorldModel) and type(world).forward is SMDPWorldModel.forward
            and "forward" not in world.__dict__ and not (world._forward_hooks or world._forward_pre_hooks)
            and not (getattr(nn_module, "_global_forward_hooks", None) or
                     getattr(nn_module, "_global_forward_pre_hooks", None)))


def _transition(world: torch.nn.Module, s: torch.Tensor, a: torch.Tensor, draws=None):
    """``(next_obs, signals [B, 3] (r̂, q, u), terminated)`` of flat rows: :meth:`SMDPWorldModel.transition`, or
    the five outputs of the world's forward: a replacement world's (:meth:`SMDPEnv.set_world`), or a world model
    whose forward is overridden, patched or hooked (the step then goes through it, as the env's does)."""
    if _plain_world_model(world):
        return world.transition(s, a, None, draws)
    nxt, r, q, term, u = world(s, a) if draws is None else world(s, a, None, draws)
    return nxt, torch.cat([r, q, u], -1), term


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
            after that; every row's random draws are unchanged and its rows are computed in whole
            tiles, so the objectives are the full computation's, bit for bit. Off with ``compile``.
        crn: common random numbers: ``none``, ``pairs`` or ``population`` (fused path only).
        lcb_k: ``None``, or k of ``J_r_lcb`` (every candidate scored member-wise; k ≥ 0).
        diag_starts: ``None``, or the start states of θ's fixed-draw diagnostics.
        diag_seed: seed of those diagnostics' draws.
        workers: threads the fused path's rollouts run on: the candidates split into that many blocks,
            each rolled out on its own thread at one torch thread (torch's intra-op threads are set to 1
            while they run). The objectives are the same bits for any number (:data:`TILE`).
    """

    def __init__(self, env: SMDPEnv, population: PolicyPopulation, horizon: int = 1000, num_starts: int = 4,
                 q_average: str = "horizon", penalty_lambda: float = 1.0, rollout: str = "fused",
                 compile: bool = False, compact: bool = True, crn: str = "none", lcb_k: float | None = None,
                 diag_starts: int | None = None, diag_seed: int = 0, workers: int = 1):
        if q_average not in Q_AVERAGES:
            raise ValueError(f"unknown q_average {q_average!r}; valid choices: {', '.join(Q_AVERAGES)}")
        if rollout not in ROLLOUT_MODES:
            raise ValueError(f"unknown rollout {rollout!r}; valid choices: {', '.join(ROLLOUT_MODES)}")
        if crn not in CRN_MODES:
            raise ValueError(f"unknown crn {crn!r}; valid choices: {', '.join(CRN_MODES)}")
        needs_draws = crn != "none" or lcb_k is not None or diag_starts is not None
        if needs_draws and rollout != "fused":
            raise ValueError("crn, lcb_k and diag_starts need rollout='fused' (they pass the transition draws)")
        if lcb_k is not None and not lcb_k >= 0:
            raise ValueError(f"lcb_k must be >= 0 or None, got {lcb_k}")
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be a positive integer, got {workers!r}")
        if diag_starts is not None and not diag_starts >= 1:
            raise ValueError(f"diag_starts must be a positive integer or None, got {diag_starts}")
        self.crn, self.lcb_k, self.diag_starts, self.diag_seed = crn, lcb_k, diag_starts, diag_seed
        self.env, self.population = env, population
        self.horizon, self.num_starts = horizon, num_starts
        self.q_average, self.penalty_lambda, self.rollout = q_average, penalty_lambda, rollout
        self.compile = compile
        self.workers = 1 if compile else workers  # a compiled step runs on the calling thread
        self._pool: ThreadPoolExecutor | None = None  # the blocks' threads beside the caller's, made once
        self.compact = compact and not compile  # row subsets would recompile the graph at every size
        self._step = torch.compile(self._step_eager) if compile else self._step_eager
        self._kernels_exact: bool | None = None  # merges_theta's check of the kernels, made once

    def _step_eager(self, theta: torch.Tensor, s: torch.Tensor, live: torch.Tensor | None = None,
                    draws: tuple[torch.Tensor, torch.Tensor] | None = None):
        """One fused step for ``[P, M, obs]`` states: population actions (every row: they cost ~1 % of
        the ensemble), then the S-MDP transition of the rows ``live`` (:func:`tiled_rows`; all rows if
        ``None``) with their ``draws`` (the world's own if ``None``). Rows not in ``live`` are reported
        terminated, with zero reward, ``q`` and ``u``, where they were."""
        P, M, obs_dim = s.shape
        a = self.population(theta, s).reshape(P * M, -1)
        s = s.reshape(P * M, obs_dim)
        if live is None:
            nxt, signals, term = _transition(self.env.world, s, a, draws)
        else:
            rows, n = live
            nxt, signals, term = _transition(self.env.world, s[rows], a[rows],
                                             None if draws is None else (draws[0][rows], draws[1][rows]))
            rows = rows[:n]  # the padding's rows dropped
            nxt, term = s.index_copy(0, rows, nxt[:n]), term.new_ones(P * M, 1).index_copy_(0, rows, term[:n])
            signals = signals.new_zeros(P * M, 3).index_copy_(0, rows, signals[:n])
        r, q, u = signals.split(1, -1)
        return nxt, r, q, term, u

    def start_states(self, num_pairs: int) -> torch.Tensor:
        """``[2N, M, obs]``: M states from ρ₀ per pair, shared by the pair's two candidates (with
        ``crn="population"``, the same M states for every candidate)."""
        if self.crn == "population":
            return self.env.sample_start_states(1, self.num_starts).expand(2 * num_pairs, -1, -1).clone()
        starts = self.env.sample_start_states(num_pairs, self.num_starts)
        return torch.cat([starts, starts])

    def _population_draws(self, P: int, M: int):
        """``draws(t)`` for the population's ``P·M`` rows under :attr:`crn` (``None``: the world draws; an odd
        population, as θ alone, has no pairs)."""
        world = self.env.world
        if self.crn == "none" or world.next_state != "sample" or (self.crn == "pairs" and P % 2):
            return None
        if self.crn == "pairs":  # rows of candidate k and k + P/2 see the same draw
            def draws(t):
                pick, noise = world.draw(P // 2 * M)
                return torch.cat([pick, pick]), torch.cat([noise, noise])
        else:  # one draw per start, the same for every candidate (row = p·M + m)
            def draws(t):
                pick, noise = world.draw(M)
                return pick.repeat(P), noise.repeat(P, 1)
        return draws

    def _member_draws(self, P: int, M: int, generator: torch.Generator | None = None):
        """``draws(t)`` for ``P·M·K`` rows laid out ``(p, m, k)``: row ``(p, m, k)`` steps with elite k's
        Gaussian and the noise of ``(p, m)``, the same for every k (each member its own MDP, one noise).
        The noise follows :attr:`crn` across candidates (``pairs``: candidate k's and k + P/2's are equal);
        with ``next_state="mean"`` it is 0 (each member's mean)."""
        world = self.env.world
        elites = world.ensemble.elites
        K = elites.numel()
        crn = self.crn if P % 2 == 0 else "none"

        def draws(t):
            n = {"none": P * M, "pairs": P // 2 * M, "population": M}[crn]
            _, noise = world.draw(n, generator)
            if world.next_state == "mean":
                noise = torch.zeros_like(noise)
            if crn == "pairs":
                noise = torch.cat([noise, noise])
            elif crn == "population":
                noise = noise.repeat(P, 1)
            return elites.repeat(P * M), noise.repeat_interleave(K, 0)
        return draws

    def _objectives(self, r, q, u, alive, P: int, M: int) -> dict[str, torch.Tensor]:
        """``J_r, J_q, J_pen, length, diverged`` of ``[P·M, H]`` rollouts (means over each candidate's M)."""
        H = self.horizon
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

    def _member_objectives(self, candidates: torch.Tensor, starts: torch.Tensor,
                           generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """The objectives of ``candidates`` from ``starts [P, M, obs]`` in each elite's MDP: every entry of
        :meth:`_objectives` over all ``M·K`` rows of a candidate, plus ``J_r_members [P, K]`` (mean over
        starts; ``−inf`` for a member whose rollout from some start diverged)."""
        P, M, obs_dim = starts.shape
        K = self.env.world.ensemble.elites.numel()
        rows = starts.unsqueeze(2).expand(P, M, K, obs_dim).reshape(P, M * K, obs_dim)
        r, q, u, alive = self._fused(candidates, rows, self._member_draws(P, M, generator))
        out = self._objectives(r, q, u, alive, P, M * K)
        out["J_r_members"] = self._member_returns(r, q, u, alive, P, M)
        return out

    def _member_returns(self, r, q, u, alive, P: int, M: int) -> torch.Tensor:
        """``J_r_members [P, K]`` of member-wise rollouts laid out ``(p, m, k)`` (:meth:`_member_draws`): each
        member's return averaged over the M starts, ``−inf`` where one of its rollouts diverged."""
        live = alive.bool()
        K = r.shape[0] // (P * M)
        j = torch.where(live, r, torch.zeros_like(r)).sum(-1).reshape(P, M, K)
        bad = (live & torch.isneginf(q)).any(-1).reshape(P, M, K).any(1)
        return torch.where(bad, torch.full_like(bad, -float("inf"), dtype=j.dtype), j.mean(1))

    @torch.inference_mode()
    def member_returns(self, candidates: torch.Tensor, starts: torch.Tensor | None = None) -> torch.Tensor:
        """``[P, K]``: each candidate's model return (mean over its starts) in each elite member's own MDP,
        every member with the same noise (``starts`` default: :meth:`start_states`)."""
        candidates = candidates.to(self.env.device)
        if starts is None:
            starts = self.start_states(candidates.shape[0] // 2) if candidates.shape[0] % 2 == 0 else \
                self.env.sample_start_states(candidates.shape[0], self.num_starts)
        return self._member_objectives(candidates, starts)["J_r_members"]

    @torch.inference_mode()
    def evaluate_theta(self, theta: torch.Tensor) -> dict[str, float]:
        """θ's own model return ``J_r``, ``J_q`` and ``length`` (and, with ``diag_starts``, its member-wise
        returns: ``J_r_member_min/max/std`` and ``J_r_lcb`` at k = ``lcb_k`` or 1), as floats.

        Without ``diag_starts``: θ alone through :meth:`evaluate`, from ``num_starts`` fresh start states
        (it draws from the env's generators). With it: ``diag_starts`` starts and draws from a generator seeded with
        ``diag_seed`` at every call (the env's generators untouched), so two calls on the same θ agree
        exactly and successive iterates are compared under the same draws."""
        if self.diag_starts is None:
            out = self.evaluate(theta.unsqueeze(0), self.env.sample_start_states(1, self.num_starts))
            return {k: float(v[0]) for k, v in out.items() if v.dim() == 1}
        segments, finish = self._theta_segments(theta)
        return finish([self._run(*segment) for segment in segments])

    def _theta_segments(self, theta: torch.Tensor):
        """θ's diagnostic rollouts with their draws made, in the order :meth:`evaluate_theta` makes them:
        ``(segments, finish)``, ``segments`` a list of ``(theta [p, d], starts [p, m, obs], pre)`` to run
        (:meth:`_run`), ``finish`` the map from their ``(r, q, u, alive)`` to :meth:`evaluate_theta`'s dict."""
        theta = theta.to(self.env.device).unsqueeze(0)
        M = self.num_starts
        if self.diag_starts is None:  # evaluate()'s fused path for θ alone, from the env's generators
            starts = self.env.sample_start_states(1, M)
            segment = (theta, starts, self._all_draws(self._population_draws(1, M), M))

            def finish(parts):
                out = self._objectives(*parts[0], 1, M)
                return {k: float(v[0]) for k, v in out.items() if v.dim() == 1}
            return [segment], finish
        D = self.diag_starts
        gen = torch.Generator(device=self.env.device).manual_seed(self.diag_seed)
        init = self.env.init_states
        starts = init[torch.randint(init.shape[0], (1, D), device=self.env.device, generator=gen)]
        world = self.env.world
        draws = (lambda t: world.draw(D, gen)) if world.next_state == "sample" else None
        own = (theta, starts, self._all_draws(draws, D))
        K = world.ensemble.elites.numel()
        rows = starts.unsqueeze(2).expand(1, D, K, starts.shape[-1]).reshape(1, D * K, -1)
        members = (theta, rows, self._all_draws(self._member_draws(1, D, gen), D * K))

        def finish(parts):
            (r, q, u, alive), member_parts = parts
            out = {k: float(v[0]) for k, v in self._objectives(r, q, u, alive, 1, D).items()}
            j = self._member_returns(*member_parts, 1, D)[0]
            k = 1.0 if self.lcb_k is None else self.lcb_k
            out.update(J_r_member_min=float(j.min()), J_r_member_max=float(j.max()),
                       J_r_member_std=float(j.std(unbiased=False)),
                       J_r_lcb=float(lower_confidence_bound(j.unsqueeze(0), k)[0]))
            return out
        return [own, members], finish

    @property
    def merges_theta(self) -> bool:
        """Whether :meth:`evaluate_with_theta` runs θ's rows in the population's rollout: the fused path
        without ``compile`` or ``lcb_k``, ``diag_starts`` a multiple of ``num_starts``, and kernels that give θ's
        rows the bits they get alone, checked once on this machine for this model's shapes: the ensemble's on
        one tile alone and inside 33 (:func:`tiles_are_independent`), the policy's on θ's rows regrouped as
        candidates of ``num_starts`` rows (:func:`regrouping_is_exact`; at 1 or 2 rows per candidate MKL's
        Intel path gives other bits, so a quick preset with ``diag_starts`` scores θ alone)."""
        if not (self.rollout == "fused" and not self.compile and self.lcb_k is None
                and (self.diag_starts is None or self.diag_starts % self.num_starts == 0)):
            return False
        if self._kernels_exact is None:
            ensemble, init = self.env.world.ensemble, self.env.init_states
            D = self.diag_starts
            rows = [1] if D is None else [D, D * ensemble.elites.numel()]  # θ's own rows, its member rows
            self._kernels_exact = (tiles_are_independent(ensemble, init)
                                   and regrouping_is_exact(self.population, init, self.num_starts, rows))
        return self._kernels_exact

    @torch.inference_mode()
    def evaluate_with_theta(self, candidates: torch.Tensor, theta: torch.Tensor,
                            after_theta_draws: Callable[[], None] | None = None
                            ) -> tuple[dict[str, torch.Tensor], dict[str, float]]:
        """``(evaluate(candidates), evaluate_theta(theta))`` with θ's draws made first, as a loop that scores
        θ and then evaluates the next population makes them, in one batched rollout: θ's rows ride beside
        the population's instead of stepping alone through H latency-bound steps. The ensemble computes every
        row in whole tiles (:data:`TILE`) and :attr:`merges_theta` checks that the kernels give θ's rows their
        bits alone, so each number is what the two calls give one after the other, and the generators end where
        theirs do (tested). ``after_theta_draws()`` is called between θ's draws and
        the population's (:class:`~torchrl_bies.trainers.loop.ESLoop` saves its resume point there). Where
        the rows cannot share one rollout (not :attr:`merges_theta`, an odd population, draws for some rows
        only) it is the two calls.

        Example:
            >>> objectives, model = problem.evaluate_with_theta(searcher.ask(), theta)  # doctest: +SKIP
            >>> objectives["J_r"].shape, model["J_r"]  # doctest: +SKIP
            (torch.Size([64]), 3121.4)
        """
        P, M = candidates.shape[0], self.num_starts
        if not (self.merges_theta and P % 2 == 0):
            model = self.evaluate_theta(theta)
            if after_theta_draws is not None:
                after_theta_draws()
            return self.evaluate(candidates), model
        segments, finish = self._theta_segments(theta)
        if after_theta_draws is not None:
            after_theta_draws()
        candidates = candidates.to(self.env.device)
        starts = self.start_states(P // 2)
        segments = [(candidates, starts, self._all_draws(self._population_draws(P, M), P * M)), *segments]
        if len({seg[2] is None for seg in segments}) > 1:  # some rows with draws, some the world's mean
            parts = [self._run(*seg) for seg in segments]
        else:  # every segment as candidates of M rows (θ's own repeated), one rollout
            sizes = [seg[1].shape[0] * seg[1].shape[1] for seg in segments]
            thetas = torch.cat([seg[0].repeat_interleave(seg[1].shape[1] // M, 0) for seg in segments])
            rows = torch.cat([seg[1].reshape(-1, M, seg[1].shape[-1]) for seg in segments])
            pre = None if segments[0][2] is None else tuple(
                torch.cat([seg[2][i] for seg in segments], 1) for i in range(2))
            parts = list(zip(*(x.split(sizes) for x in self._run(thetas, rows, pre))))
        return self._objectives(*parts[0], P, M), finish(parts[1:])

    @torch.inference_mode()
    def evaluate(self, candidates: torch.Tensor, starts: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Objectives of ``candidates [P, d]``: antithetic pairs ``k`` and ``k + P/2`` share their ``starts``
        (default :meth:`start_states`, for an even P; give an odd population its ``starts [P, M, obs]``)."""
        P = candidates.shape[0]
        candidates = candidates.to(self.env.device)
        if starts is None:
            starts = self.start_states(P // 2)
        M = starts.shape[1]
        if self.lcb_k is not None:  # every candidate in every elite's MDP: J_r the members' mean, and its LCB
            out = self._member_objectives(candidates, starts)
            out["J_r"] = torch.where(torch.isneginf(out["J_r"]), out["J_r"], out["J_r_members"].mean(-1))
            out["J_r_lcb"] = torch.where(torch.isneginf(out["J_r"]), out["J_r"],
                                         lower_confidence_bound(out["J_r_members"], self.lcb_k))
            return out
        if self.rollout == "fused":
            r, q, u, alive = self._fused(candidates, starts, self._population_draws(P, M))
        else:
            r, q, u, alive = self._env_rollout(candidates, starts)
        return self._objectives(r, q, u, alive, P, M)

    def _fused(self, theta, starts, draws=None):
        """``r, q, u, alive [P·M, H]`` of candidates ``theta [P, d]`` from ``starts [P, M, obs]``.

        The transition draws of all ``H`` steps are made first, in step order, on the calling thread
        (``draws(t)``, or the world's own for every row), so the generators end where the env path's do,
        whenever the rollouts end; the candidates then run as :attr:`workers` blocks, each on its own
        thread with its own early stop and compaction."""
        return self._run(theta, starts, self._all_draws(draws, starts.shape[0] * starts.shape[1]))

    def _run(self, theta, starts, pre):
        """:meth:`_fused` with its draws made: ``pre`` is :meth:`_all_draws`' (``None``: the world draws
        nothing)."""
        P, M, _ = starts.shape
        bounds = torch.linspace(0, P, min(self.workers, P) + 1).round().long().tolist()
        blocks = [(b, e) for b, e in zip(bounds[:-1], bounds[1:]) if e > b]

        def block(span):
            b, e = span
            mine = None if pre is None else tuple(x[:, b * M:e * M] for x in pre)
            return self._fused_block(theta[b:e], starts[b:e], mine)

        def pool_block(span):
            # a pool thread's OpenMP/BLAS thread count is its own and starts at the process default
            # (OMP_NUM_THREADS, else every core), not at the caller's 1: set it here, or each of its ops
            # spreads over the cores the other blocks run on (2 blocks on 2 cores: 1.78 s against 1.48 s
            # per population, medians of 4 rounds, on an AMD EPYC with OMP_NUM_THREADS=2; the same bits)
            torch.set_num_threads(1)
            return block(span)

        if len(blocks) == 1:
            parts = [block(blocks[0])]
        else:
            with intra_op_threads(1):  # one core per block: the blocks are the parallelism
                if self._pool is None:
                    self._pool = ThreadPoolExecutor(self.workers - 1, thread_name_prefix="smdp-block")
                rest = [self._pool.submit(pool_block, span) for span in blocks[1:]]
                parts = [block(blocks[0])] + [f.result() for f in rest]
        return tuple(torch.cat(x, 0) for x in zip(*parts))

    def _all_draws(self, draws, rows: int):
        """``(member [H, rows], noise [H, rows, obs + 1])`` of every step (``None``: a world that draws
        nothing, ``next_state="mean"`` without given draws)."""
        world = self.env.world
        if draws is None:
            if getattr(world, "next_state", None) != "sample":
                return None
            draws = lambda t: world.draw(rows)  # noqa: E731 - what the world would draw at every step
        picks, noises = zip(*(draws(t) for t in range(self.horizon)))
        return torch.stack(picks), torch.stack(noises)

    def _fused_block(self, theta, starts, pre):
        P, M, _ = starts.shape
        # a copy made here is an inference tensor like every later state, so a compiled step sees one kind (a
        # normal tensor's extra dispatch key would recompile the graph at the second step)
        s = starts.reshape(P * M, -1).clone()
        alive = torch.ones(P * M, dtype=torch.bool, device=s.device)
        live = tiled_rows(P * M, device=s.device)  # the rows computed (padded to whole tiles), None: all
        rs, qs, us, alives = [], [], [], []
        for t in range(self.horizon):
            d = None if pre is None else (pre[0][t], pre[1][t])
            nxt, r, q, term, u = self._step(theta, s.reshape(P, M, -1), live, d)
            rs.append(r.squeeze(-1)); qs.append(q.squeeze(-1)); us.append(u.squeeze(-1))
            alives.append(alive)
            alive = alive & ~term.squeeze(-1)
            if t % 16 == 15:  # a host sync: only every 16 steps
                if not alive.any():
                    break
                if self.compact:  # from now on the ensemble only runs on the rows still alive
                    live = tiled_rows(P * M, alive.nonzero().squeeze(-1))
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
