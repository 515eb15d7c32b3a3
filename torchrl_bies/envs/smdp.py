"""``SMDPEnv``: the learned S-MDP as a TorchRL ``ModelBasedEnvBase``.

One step runs the ensemble on ``(smdp_state, action)`` for every row at once (``observation`` is the policy's copy)
and writes, under ``"next"``:

- ``observation``: ``s + Δs`` from one uniformly drawn elite's Gaussian per row
  (``next_state="sample"``, MOPO) or the elite mean (``next_state="mean"``);
- ``reward``: r̂, the ensemble-mean predicted reward;
- ``q``: the ensemble disagreement ``−max_{i,j} ||μ_i − μ_j||²`` over the members'
  predicted means of ``[Δs, r]`` (the paper's uncertainty signal, ``q ≤ 0``);
- ``u`` (``penalty=True``): MOPO's penalty ``max_i ||σ_i||₂``;
- ``terminated`` from the task's termination function, ``truncated`` (after
  ``max_steps`` steps; never without it), ``done``.

A row whose prediction is non-finite (a diverging member) terminates, keeps its
current observation and gets ``reward = u = 0`` and ``q = −inf``: the members
disagree without bound, so it is the worst disagreement there is, never the best
(``q = 0``). Everything else stays finite.

The env's state lives under its own key, ``"smdp_state"``; ``"observation"`` is a
copy of it for the policy. Observation transforms (``ObservationNorm``,
``VecNormV2``, ...) applied in place on ``"observation"`` therefore compose as on
any TorchRL env: the dynamics never read the transformed values back. The state is
an entry of ``observation_spec``, not of ``state_spec``: TorchRL's ``step_mdp`` carries
``state_spec`` entries over from the *current* tensordict (they are inputs that a step
does not produce, like a physics parameter), so a state there would never advance
(``tests/envs/test_smdp.py`` shows it). A replay buffer therefore stores it beside
``"observation"``; exclude it from what you store, not from the env's spec.
``q`` and ``u`` at reset are 0: placeholders (no transition has happened), not a
measurement; for ``q`` that is the best value, so never read a reset row's ``q``.

A batched env (``batch_size=[B]``) is ``batch_locked``: its specs have the batch, and a step with TorchRL's
``"_step"`` mask (``rollout(break_when_all_done=True)``) computes only the rows it names; the others keep their
state, step count and done flags, with zero reward, ``q`` and ``u``. A stepped row gets the random draws and,
up to 512 rows (the ensemble's block, ``chunk_rows``), the bits of a step of every row; in a larger batch the
blocks regroup and the last bits may differ. An unbatched env takes tensordicts of any batch.

``reset`` resets: every row (or the rows of ``"_reset"``) gets a start state from
ρ₀ (``init_states``, e.g. the dataset's episode starts). To start from states of
your own (MOPO's branched rollouts from dataset states), pass them as
``"start_state"`` in the reset tensordict. ``max_steps`` sets ``truncated`` after that
many steps (the step count is the ``"step_count"`` entry).

Example:
    >>> import torch
    >>> from torchrl_bies.models.ensemble import GaussianEnsemble
    >>> from torchrl_bies.models.termination import hopper
    >>> model = GaussianEnsemble(11, 3, num_members=3, num_elites=2, hidden=(16,), weight_decay=(0., 0.))
    >>> env = SMDPEnv(model, init_states=torch.zeros(10, 11) + torch.tensor([1.25] + [0.] * 10),
    ...               termination_fn=hopper, action_low=-1.0, action_high=1.0, batch_size=[4])
    >>> td = env.rollout(5, break_when_any_done=False)
    >>> td["next", "q"].shape
    torch.Size([4, 5, 1])
"""
from __future__ import annotations

from typing import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs.model_based import ModelBasedEnvBase

from torchrl_bies.models.ensemble import GaussianEnsemble, Workspace

__all__ = ["SMDPEnv", "SMDPWorldModel", "NEXT_STATE_MODES", "STATE_KEY", "START_KEY"]

#: where the env keeps its state (``"observation"`` is a copy of it for the policy)
STATE_KEY = "smdp_state"
#: the reset entry that starts rows from given states instead of ρ₀
START_KEY = "start_state"

NEXT_STATE_MODES = ("sample", "mean")
MEMBER_SETS = ("all", "elites")


class SMDPWorldModel(nn.Module):
    """The S-MDP transition on tensors: ``(s, a) -> (s', r̂, q, terminated, u)`` for a batch (always five).

    Args:
        ensemble: the trained :class:`GaussianEnsemble`.
        termination_fn: ``fn(obs, action, next_obs) -> [..., 1] bool``.
        next_state: ``"sample"`` (a random elite's Gaussian per row) or ``"mean"`` (elite mean).
        penalty: kept for the env's spec (whether it emits ``u``); ``u`` is always computed and returned.

    Without autograd a step keeps the ensemble's activations and outputs in buffers reused from step to step
    (a :class:`~torchrl_bies.models.ensemble.Workspace`, one set per thread): the same ops on the same values
    as allocating them (the same bits), without the page faults of fresh large tensors on CPU
    (``benchmarks/peer.py``). What a step returns is always the caller's own.
    """

    def __init__(self, ensemble: GaussianEnsemble, termination_fn: Callable, next_state: str = "sample",
                 penalty: bool = True, uncertainty_members: str = "all"):
        super().__init__()
        if next_state not in NEXT_STATE_MODES:
            raise ValueError(f"unknown next_state {next_state!r}; valid choices: {', '.join(NEXT_STATE_MODES)}")
        if uncertainty_members not in MEMBER_SETS:
            raise ValueError(f"unknown uncertainty_members {uncertainty_members!r}; valid choices: "
                             f"{', '.join(MEMBER_SETS)}")
        self.ensemble = ensemble
        self.termination_fn = termination_fn
        self.next_state = next_state
        self.penalty = penalty
        self.uncertainty_members = uncertainty_members
        self.generator: torch.Generator | None = None
        self.grad = False  # the S-MDP is a simulator: no autograd graph unless asked for
        self.chunk_rows = 512  # rows per ensemble forward (benchmarks/rollout.py: best rate at ~512)
        self._work = Workspace()  # the buffers of steps without autograd (one set per thread)
        self._aranges: dict[torch.device, torch.Tensor] = {}  # row indices, kept between steps

    def forward(self, obs: torch.Tensor, action: torch.Tensor, rows: torch.Tensor | None = None,
                draws: tuple[torch.Tensor, torch.Tensor] | None = None):
        """One transition for every row; ``rows`` (indices into the flattened batch) restricts the
        ensemble to those rows (the others are reported terminated, with zero reward, ``q`` and ``u``
        and their observation unchanged). The random draws are made for every row either way, so a
        row's transition never depends on which other rows were computed.

        ``draws``: the rows' ``(member, noise)`` from :meth:`draw` (or made by the caller: e.g. one draw
        shared by the rows of an antithetic pair, or one fixed member per row) instead of fresh draws
        from :attr:`generator`; given draws set the next state in either ``next_state`` mode."""
        batch_shape = obs.shape[:-1]
        next_obs, signals, terminated = self.transition(obs.reshape(-1, obs.shape[-1]),
                                                        action.reshape(-1, action.shape[-1]), rows, draws)
        reward, q, u = signals.unbind(-1)
        return (next_obs.reshape(*batch_shape, -1), reward.reshape(*batch_shape, 1), q.reshape(*batch_shape, 1),
                terminated.reshape(*batch_shape, 1), u.reshape(*batch_shape, 1))

    def transition(self, obs: torch.Tensor, action: torch.Tensor, rows: torch.Tensor | None = None,
                   draws: tuple[torch.Tensor, torch.Tensor] | None = None
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`forward` on flat rows (``obs [B, obs_dim]``, ``action [B, act_dim]``) with its signals
        packed: ``(next_obs [B, obs_dim], signals [B, 3], terminated [B, 1])``, the signals' columns r̂, q, u
        (the same bits as :meth:`forward`'s; a simulator's inner loop keeps them together)."""
        with torch.set_grad_enabled(self.grad and torch.is_grad_enabled()):
            return self._forward(obs, action, rows, draws)

    def draw(self, num_rows: int, generator: torch.Generator | None = None, obs_dim: int | None = None
             ) -> tuple[torch.Tensor, torch.Tensor]:
        """The random part of ``num_rows`` sampled transitions: ``(member [B], noise [B, obs + 1])``, the
        member a uniformly drawn elite (an index into the ensemble's members), the noise standard normal.
        Drawn from ``generator`` (default :attr:`generator`), in the order ``forward`` draws them."""
        elites = self.ensemble.elites
        gen = self.generator if generator is None else generator
        device = elites.device
        obs_dim = self.ensemble.obs_dim if obs_dim is None else obs_dim
        pick = elites[torch.randint(elites.numel(), (num_rows,), device=device, generator=gen)]
        noise = torch.randn(num_rows, obs_dim + 1, device=device, generator=gen)
        return pick, noise

    def _forward(self, s_all: torch.Tensor, a_all: torch.Tensor, rows: torch.Tensor | None = None,
                 draws: tuple[torch.Tensor, torch.Tensor] | None = None):
        elites = self.ensemble.elites
        B_all = s_all.shape[0]
        sampled = self.next_state == "sample" or draws is not None  # given draws: their members' Gaussians
        if sampled:  # the elite and the Gaussian noise of every row
            pick_all, noise_all = self.draw(B_all, obs_dim=s_all.shape[-1]) if draws is None else draws
            if pick_all.shape != (B_all,) or noise_all.shape != (B_all, s_all.shape[-1] + 1):
                raise ValueError(f"draws must be ([{B_all}], [{B_all}, {s_all.shape[-1] + 1}]), got "
                                 f"({list(pick_all.shape)}, {list(noise_all.shape)})")
        s, a = (s_all, a_all) if rows is None else (s_all[rows], a_all[rows])
        B = s.shape[0]
        # without autograd the ensemble's activations and outputs live in buffers kept between steps
        work = None if torch.is_grad_enabled() or torch.compiler.is_compiling() or \
            not isinstance(self.ensemble, GaussianEnsemble) else self._work
        if work is not None:  # the same ops on the same values as below: the same bits, no large allocation
            ens = self.ensemble
            out = work.buffer("out", (ens.num_members, B, 2 * ens.out_dim), s)
            if B <= self.chunk_rows:
                ens.head_output(s, a, out=out, work=work)
            else:  # cache-sized blocks: ~1.5x faster on CPU
                for sc, ac, oc in zip(s.split(self.chunk_rows), a.split(self.chunk_rows),
                                      out.split(self.chunk_rows, 1)):
                    ens.head_output(sc, ac, out=oc, work=work)
            mean_all, logvar_all = ens.split_output(out, work)
        elif B > self.chunk_rows:  # cache-sized blocks: large batches run ~1.5x faster on CPU
            parts = [self.ensemble(sc, ac) for sc, ac in zip(s.split(self.chunk_rows), a.split(self.chunk_rows))]
            mean_all, logvar_all = (torch.cat(x, dim=1) for x in zip(*parts))
        else:
            mean_all, logvar_all = self.ensemble(s, a)  # [E, B, D]
        # r̂, q and u from the members chosen by ``uncertainty_members`` (all: the paper's ensemble, MOPO's u)
        if self.uncertainty_members == "all":
            mean_u, logvar_u = mean_all, logvar_all
        else:
            mean_u, logvar_u = mean_all[elites], logvar_all[elites]
        reward = GaussianEnsemble.reward(mean_u).mean(0)  # the encoding of the targets lives with the model
        mu = mean_u.transpose(0, 1).contiguous()  # [B, M, D]: one copy (cdist copies each operand it gets strided)
        # direct differences (not |a|²+|b|²−2ab, which loses the small disagreements to float32 rounding)
        q = -torch.cdist(mu, mu, compute_mode="donot_use_mm_for_euclid_dist").flatten(1).amax(-1).square()
        # the next state comes from the elites; only the picked member's row is read (no [K, B, D] copies)
        if sampled:
            pick, noise = (pick_all, noise_all) if rows is None else (pick_all[rows], noise_all[rows])
            idx = self._arange(B, s.device)
            delta = mean_all[pick, idx] + torch.exp(0.5 * logvar_all[pick, idx]) * noise
        else:
            delta = mean_all[elites].mean(0)
        next_obs = GaussianEnsemble.next_state(s, delta)
        terminated = self.termination_fn(s, a, next_obs).reshape(B, 1)
        var = logvar_u.exp() if work is None else torch.exp(logvar_u, out=work.buffer("var", logvar_u.shape, s))
        u = var.sum(-1).amax(0).sqrt()  # MOPO: max over members of ||σ||₂
        signals = torch.stack([reward, q, u], -1)  # [B, 3]: one finiteness check, one mask
        finite = torch.isfinite(torch.cat([next_obs, signals], -1)).all(-1, keepdim=True)
        # a non-finite prediction terminates its row with q = -inf (worst, never best); r̂, u and s' stay finite.
        # On CPU, where reading the flag costs no device sync, the masks are skipped when every row is finite.
        if s.device.type != "cpu" or torch.compiler.is_compiling() or not bool(finite.all()):
            next_obs, bad = torch.where(finite, next_obs, s), ~finite
            signals = signals.masked_fill(bad, 0.0)
            signals[:, 1:2].masked_fill_(bad, -float("inf"))
            terminated = terminated | bad
        if rows is not None:  # back to the full batch: the rows not computed stay put, terminated
            next_obs = s_all.index_copy(0, rows, next_obs)
            signals = signals.new_zeros(B_all, 3).index_copy_(0, rows, signals)
            terminated = terminated.new_ones(B_all, 1).index_copy_(0, rows, terminated)
        return next_obs, signals, terminated

    def _arange(self, n: int, device: torch.device) -> torch.Tensor:
        """``torch.arange(n)`` on ``device``, kept between steps (a view of the longest made so far; made afresh
        while compiling, where a cache the graph mutates would cost a recompile)."""
        if torch.compiler.is_compiling():
            return torch.arange(n, device=device)
        cached = self._aranges.get(device)
        if cached is None or cached.numel() < n:
            with torch.inference_mode(False):  # a normal tensor: steps in and out of inference mode share it
                cached = self._aranges[device] = torch.arange(max(n, 1024), device=device)
        return cached[:n]


class SMDPEnv(ModelBasedEnvBase):
    """The S-MDP of a trained ensemble as a TorchRL env.

    Keys (``B`` the batch, ``obs``/``act`` the task's dims):

    ===========================  ===========  ==============================================================
    key                          shape        meaning
    ===========================  ===========  ==============================================================
    ``"observation"``            [B, obs]     the state, for the policy (transforms may rewrite it freely)
    ``"smdp_state"``             [B, obs]     the same state, read by the dynamics (the env owns it)
    ``"action"``                 [B, act]     the task's action bounds (the spec's; an action outside them
                                              is not clipped: the model extrapolates)
    ``("next", "reward")``       [B, 1]       r̂, the mean of the members' predicted rewards
    ``("next", "q")``            [B, 1]       ``−max_ij ||μ_i − μ_j||²`` over the members' means (≤ 0; the
                                              paper's uncertainty signal; ``−inf`` for a diverged row)
    ``("next", "u")``            [B, 1]       MOPO's penalty ``max_i ||σ_i||₂`` (``penalty=True``)
    ``("next", "terminated")``   [B, 1]       the task's termination function on ``(s, a, s')``, or a
                                              non-finite prediction
    ``("next", "truncated")``    [B, 1]       ``step_count ≥ max_steps`` (never without ``max_steps``)
    ``"step_count"``             [B, 1]       steps since the row's reset (``max_steps`` only)
    ===========================  ===========  ==============================================================

    ``q``, ``u``, ``step_count`` and ``"smdp_state"`` are entries of ``observation_spec`` beside
    ``"observation"``: a policy that concatenates every observation entry would read the uncertainty signals
    and the step count too; give it ``"observation"`` only.

    Reproducibility: the env draws from its own two generators (start states; transitions), seeded by
    ``seed`` or :meth:`set_seed`; ``torch.manual_seed`` does not reach them. Workers of a ``SerialEnv`` or
    ``ParallelEnv`` built from one ``seed`` draw alike: give each its own seed, or call the batched env's
    ``set_seed(k)``, which seeds worker ``i`` with a seed of its own.

    Args:
        ensemble: the trained :class:`GaussianEnsemble`.
        init_states: ρ₀, start states ``[N, obs_dim]`` drawn uniformly at reset.
        termination_fn: ``fn(obs, action, next_obs) -> terminated``; see
            :mod:`torchrl_bies.models.termination`.
        action_low: lower action bound (scalar or ``[act_dim]``).
        action_high: upper action bound.

    Keyword Args:
        next_state: ``"sample"`` (default) or ``"mean"``.
        penalty: emit MOPO's penalty ``u`` (default ``True``).
        q_key: key of the disagreement signal (default ``"q"``).
        u_key: key of the penalty (default ``"u"``).
        device: where the env and the ensemble live.
        batch_size: the env batch size (``[]`` by default; a reset tensordict may bring its own).
        seed: seed of the env's own generators: one for start states (ρ₀ draws, resets), one for the
            transitions (elite choice, Gaussian noise), so that resets never shift the transition noise.
        uncertainty_members: members behind r̂, ``q`` and ``u``: ``all`` (default; the paper's ensemble,
            MOPO's penalty) or ``elites``. The next state always comes from the elites.
        max_steps: truncate rows after this many steps (default ``None``: never; horizons are the caller's).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.envs import ObservationNorm, TransformedEnv
        >>> from torchrl_bies.models.ensemble import GaussianEnsemble
        >>> from torchrl_bies.models.termination import halfcheetah  # never terminates
        >>> model = GaussianEnsemble(17, 6, num_members=3, num_elites=2, hidden=(16,), weight_decay=(0., 0.))
        >>> env = SMDPEnv(model, torch.zeros(10, 17), halfcheetah, -1.0, 1.0, batch_size=[4], max_steps=3, seed=0)
        >>> env.rollout(10, break_when_any_done=False)["next", "truncated"][0, :4, 0].tolist()
        [False, False, True, False]
        >>> normed = TransformedEnv(env, ObservationNorm(loc=1.0, scale=2.0, in_keys=["observation"]))
        >>> td = normed.reset()
        >>> bool((td["observation"] == td["smdp_state"] * 2.0 + 1.0).all())  # the state is untouched
        True
        >>> start = env.reset(TensorDict(start_state=torch.ones(4, 17), batch_size=[4]))  # given starts
        >>> bool((start["observation"] == 1).all())
        True
    """

    def __init__(self, ensemble: GaussianEnsemble, init_states: torch.Tensor, termination_fn: Callable,
                 action_low, action_high, *, next_state: str = "sample", penalty: bool = True,
                 q_key: str = "q", u_key: str = "u", device="cpu", batch_size=None, seed: int | None = None,
                 uncertainty_members: str = "all", max_steps: int | None = None):
        if max_steps is not None and not (isinstance(max_steps, int) and max_steps > 0):
            raise ValueError(f"max_steps must be a positive integer or None, got {max_steps!r}")
        world = SMDPWorldModel(ensemble, termination_fn, next_state, penalty, uncertainty_members)
        out_keys = [STATE_KEY, "reward", q_key, "terminated", u_key]
        module = TensorDictModule(world, in_keys=[STATE_KEY, "action"], out_keys=out_keys)
        super().__init__(module, device=device, batch_size=torch.Size(batch_size or []))
        self.q_key, self.u_key, self.penalty, self.max_steps = q_key, u_key, penalty, max_steps
        obs_dim, act_dim = ensemble.obs_dim, ensemble.act_dim
        self.init_states = init_states.to(self.device, torch.float32)
        if self.init_states.ndim != 2 or self.init_states.shape[-1] != obs_dim:
            raise ValueError(f"init_states must be [N, {obs_dim}], got {list(self.init_states.shape)}")
        bs = self.batch_size
        obs_spec = {"observation": Unbounded(shape=(*bs, obs_dim), device=self.device),
                    STATE_KEY: Unbounded(shape=(*bs, obs_dim), device=self.device),
                    q_key: Unbounded(shape=(*bs, 1), device=self.device)}
        if max_steps is not None:
            obs_spec["step_count"] = Bounded(low=0, high=torch.iinfo(torch.int64).max, shape=(*bs, 1),
                                             dtype=torch.int64, device=self.device)
        if penalty:
            obs_spec[u_key] = Unbounded(shape=(*bs, 1), device=self.device)
        self.observation_spec = Composite(**obs_spec, shape=bs)
        low = torch.as_tensor(action_low, dtype=torch.float32).expand(act_dim)
        high = torch.as_tensor(action_high, dtype=torch.float32).expand(act_dim)
        self.action_spec = Bounded(low=low.expand(*bs, act_dim), high=high.expand(*bs, act_dim),
                                   shape=(*bs, act_dim), device=self.device)
        self.reward_spec = Unbounded(shape=(*bs, 1), device=self.device)
        flag = Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=bs)
        self._generator = torch.Generator(device=self.device)  # transitions
        self._reset_generator = torch.Generator(device=self.device)  # start states
        self._set_seed(seed)
        world.generator = self._generator
        # a batched env's specs carry its batch: TorchRL must not slice its tensordicts to the rows it steps
        # (its partial steps hand this env the "_step" mask instead); an unbatched one takes any batch
        self._batch_locked = len(self.batch_size) > 0

    @property
    def world(self) -> SMDPWorldModel:
        """The transition on tensors (``(s, a) -> (s', r̂, q, terminated, u)``; ``transition`` gives them packed)."""
        return self.world_model.module

    def set_world(self, module: torch.nn.Module) -> None:
        """Replaces the transition by another module with the same inputs and outputs (tests, toy tasks)."""
        self.world_model.module = module

    def _set_seed(self, seed: int | None) -> None:
        """Seeds both generators from ``seed`` (``None``: fresh OS entropy, the global RNG untouched)."""
        import numpy as np

        transition, reset = np.random.SeedSequence(seed).generate_state(2, dtype=np.uint64) % (2**63)
        self._generator.manual_seed(int(transition))
        self._reset_generator.manual_seed(int(reset))

    def rng_state(self) -> dict:
        return {"transition": self._generator.get_state(), "reset": self._reset_generator.get_state()}

    def set_rng_state(self, state: dict) -> None:
        self._generator.set_state(state["transition"])
        self._reset_generator.set_state(state["reset"])

    def sample_start_states(self, *shape: int) -> torch.Tensor:
        """``[*shape, obs]`` states drawn uniformly from ρ₀ with the env's start-state generator (the one
        resets use: reproducible with ``seed``, independent of the transition noise)."""
        idx = torch.randint(self.init_states.shape[0], shape, device=self.device, generator=self._reset_generator)
        return self.init_states[idx]

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = tensordict.keys()
        needed = [STATE_KEY, "action"] + (["step_count"] if self.max_steps is not None else [])
        if missing := [k for k in needed if k not in keys]:
            raise KeyError(f"SMDPEnv.step needs {missing} in the tensordict: {STATE_KEY!r} is the env's state and "
                           f"'step_count' its time limit's count, both written by reset and by every step (do not "
                           f"exclude them); to step from states of your own, reset with {START_KEY!r}")
        partial = tensordict.get("_step", None)  # TorchRL's partial step (batch-locked env): only these rows
        stepped = None if partial is None else partial.reshape(*tensordict.batch_size, 1).to(self.device)
        rows = None if stepped is None else stepped.reshape(-1).nonzero().squeeze(-1)
        out = self.world(tensordict.get(STATE_KEY), tensordict.get("action"), *(() if rows is None else (rows,)))
        nxt, reward, q, terminated = out[:4]
        td = {STATE_KEY: nxt, "observation": nxt.clone(), "reward": reward, self.q_key: q,
              "terminated": terminated}
        if self.penalty:
            td[self.u_key] = out[4]
        truncated = torch.zeros_like(terminated)
        if self.max_steps is not None:
            count = tensordict.get("step_count")
            count = count + 1 if stepped is None else torch.where(stepped, count + 1, count)
            td["step_count"] = count
            truncated = count >= self.max_steps
        td["truncated"] = truncated
        if stepped is not None:  # the rows not stepped keep their done flags (as TorchRL's skipped steps do)
            for flag in ("terminated", "truncated"):
                before = tensordict.get(flag, None)
                before = torch.zeros_like(td[flag]) if before is None else before.to(self.device)
                td[flag] = torch.where(stepped, td[flag], before)
        td["done"] = td["terminated"] | td["truncated"]
        return TensorDict(td, batch_size=tensordict.batch_size, device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, seed: int | None = None, **kwargs) -> TensorDictBase:
        """Start states for every row, or for the rows of ``"_reset"`` (the others keep their state):
        ``"start_state"`` of ``tensordict`` if given, else draws from ρ₀. ``reset(seed=k)`` reseeds both
        generators first (as :meth:`set_seed`), so the draws that follow are those of ``SMDPEnv(seed=k)``."""
        if kwargs:
            raise TypeError(f"SMDPEnv.reset got unexpected arguments {sorted(kwargs)}; it takes a tensordict "
                            f"(with '_reset' and/or '{START_KEY}') and seed")
        if seed is not None:
            self._set_seed(int(seed))
        batch = tensordict.batch_size if tensordict is not None and tensordict.batch_size else self.batch_size
        n = int(torch.Size(batch).numel())
        keys = tensordict.keys() if tensordict is not None else ()
        if START_KEY in keys:
            obs = tensordict.get(START_KEY).to(self.device, torch.float32).reshape(*batch, -1)
        else:
            obs = self.sample_start_states(n).reshape(*batch, -1)
        mask = None
        if "_reset" in keys and STATE_KEY in keys:  # partial reset: the other rows carry on
            mask = tensordict.get("_reset").reshape(*batch, 1).to(self.device)
            obs = torch.where(mask, obs, tensordict.get(STATE_KEY).to(self.device))
        zeros = torch.zeros(*batch, 1, device=self.device)
        flag = torch.zeros(*batch, 1, dtype=torch.bool, device=self.device)
        out = {STATE_KEY: obs, "observation": obs.clone(), self.q_key: zeros, "done": flag,
               "terminated": flag.clone(), "truncated": flag.clone()}
        if self.penalty:
            out[self.u_key] = zeros.clone()
        if self.max_steps is not None:
            count = torch.zeros(*batch, 1, dtype=torch.int64, device=self.device)
            if mask is not None and "step_count" in keys:
                count = torch.where(mask, count, tensordict.get("step_count").to(self.device))
            out["step_count"] = count
        return TensorDict(out, batch_size=batch, device=self.device)
