"""The ES loop: ask → evaluate in the S-MDP → tell, with evaluation, logging and exact resume.

:class:`ESLoop` sequences a searcher (:class:`~torchrl_bies.es.core.BiES`) and
a problem (:class:`~torchrl_bies.es.problem.SMDPProblem`); it owns no algorithm
logic. Every iteration it records the candidates' objectives, α and the model
return of θ itself (M); every ``eval_every`` iterations and at the end it
evaluates θ in the real environment (E).

One protocol drives it: :meth:`ESLoop.ask` draws the next population and evaluates it in the
S-MDP, :meth:`ESLoop.tell` updates θ from its objectives and records the iteration (TorchRL's
``Trainer`` calls the two from its collector and its hook, :mod:`torchrl_bies.trainers.hook`);
:meth:`ESLoop.step` is one ``tell(ask())`` and :meth:`ESLoop.run` steps to the end. Before a run's last
iteration, ``tell`` evaluates the next population already, in the same batched rollout as θ's own
diagnostics (``SMDPProblem.evaluate_with_theta``: the same numbers, one latency-bound rollout fewer),
and ``ask`` returns it.

Every iteration appends its row to ``history.jsonl`` (the loop's own record, exact JSON) and
``metrics.csv`` (the same rows for people and tools), then writes ``checkpoint.pt`` atomically
(searcher and problem RNG states and the number of rows, not the rows themselves: a run of n
iterations writes O(n) bytes of history, not O(n²)). A killed run restarted on the same directory
continues where it stopped and ends with the same parameters as an uninterrupted run; its files
hold the checkpoint's rows (a line written after the last checkpoint, or half of one, is dropped).

Example:
    >>> loop = ESLoop(searcher, problem, policy, evaluate=lambda p: evaluate_policy("hopper", p),
    ...               run_dir="run", score=data.stats.normalized_score)  # doctest: +SKIP
    >>> history = loop.run(iterations=100)  # doctest: +SKIP
    >>> row = loop.step(100)  # or one iteration of such a run: tell(ask(100))  # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path
from typing import Callable

import torch
from tqdm.auto import tqdm

from torchrl_bies.checkpoint import AppendedCsv, JsonLines, atomic_save, load_checkpoint
from torchrl_bies.es.problem import SMDPProblem
from torchrl_bies.es.searcher import Searcher
from torchrl_bies.policies.mlp import MLPPolicy
from torchrl_bies.runtime import show_bars

log = logging.getLogger(__name__)

__all__ = ["ESLoop", "Population", "CSV_FIELDS", "mean_length"]
CSV_FIELDS = ["iteration", "alpha", "J_r_mean", "J_r_max", "J_q_mean", "J_q_max", "J_pen_mean", "J_pen_max",
              "grad_r_norm", "grad_q_norm", "grad_cos", "g_r_norm", "g_q_norm", "step_norm",
              "sigma_R_r", "sigma_R_q", "kappa_r", "kappa_q", "diverged",
              "lr", "sigma", "scale_r", "scale_q", "multiplier", "J_q_bound", "J_r_lcb_mean",
              "model_return", "model_score", "model_J_q", "model_length", "model_return_member_min",
              "model_return_member_max", "model_return_member_std", "model_return_lcb", "eval_return", "eval_score",
              "eval_score_std", "eval_length", "front_size", "hypervolume", "wall_time_s"]


def mean_length(evaluation: dict) -> float | None:
    """The mean real episode length of a real-env evaluation (``evaluate_policy``'s ``length``), the column
    ``eval_length``: with the score it tells a policy that stays up for the whole episode from one that
    moves; ``None`` for an evaluator that does not report lengths.

    >>> mean_length({"length": [1000, 500]}), mean_length({"returns": [1.0]})
    (750.0, None)
    """
    lengths = evaluation.get("length")
    return float(sum(lengths) / len(lengths)) if lengths else None


class ESLoop:
    """Runs an ask/tell searcher on an S-MDP problem with checkpoints.

    Args:
        searcher: the searcher (:class:`~torchrl_bies.es.searcher.Searcher`).
        problem: evaluates candidate populations.
        policy: the architecture θ belongs to (evaluated in the real env).
        evaluate: ``policy -> {"returns", "score_mean", "score_std", ...}`` in the real env.
        run_dir: where ``checkpoint.pt`` and ``metrics.csv`` go.
        score: return -> normalised score.
        eval_every: real-env evaluation period in iterations.
        cloud_every: population-cloud record period in iterations.
        log: ``(metrics: dict, step: int) -> None`` (e.g. a TorchRL logger), called every iteration.
        progress: show a tqdm bar (on a terminal; written to a file, one log line per ~5 % instead).
        name: the run's name on the bar and in the log lines (e.g. the algo).
        config_key: identifies the run's configuration; a checkpoint written under another key is
            refused instead of silently continued.
        extra: run facts to keep across resumptions (e.g. the behaviour-cloning report).
    """

    def __init__(self, searcher: Searcher, problem: SMDPProblem, policy: MLPPolicy, evaluate: Callable,
                 run_dir: str | Path, score: Callable, eval_every: int = 10, cloud_every: int = 10,
                 log: Callable | None = None, progress: bool = True, config_key: str | None = None,
                 extra: dict | None = None, name: str = "BiES"):
        self.searcher, self.problem, self.policy = searcher, problem, policy
        self.evaluate_real, self.score, self.name = evaluate, score, name
        self.eval_every, self.cloud_every = eval_every, cloud_every
        self.log, self.progress = log, progress
        self.run_dir = Path(run_dir)
        self.ckpt_path = self.run_dir / "checkpoint.pt"
        self._csv = AppendedCsv(self.run_dir / "metrics.csv", CSV_FIELDS)
        self._rows = JsonLines(self.run_dir / "history.jsonl")
        self.history: list[dict] = []
        self.clouds: list[dict] = []
        self.initial_eval: dict | None = None
        self.elapsed = 0.0
        self.config_key = config_key
        self.extra = dict(extra or {})
        self.iterations: int | None = None  # the run's length, set by ask / step / run
        self._pending: Population | None = None  # the population asked for and not told yet
        self._ahead: tuple[Population, float] | None = None  # the next population, evaluated beside θ by the
        # last tell, and the seconds that took
        self._resume_point: dict = {}  # with it: the searcher's and problem's states from before it was drawn
        self._resumed: bool | None = None  # resume()'s answer, once the checkpoint has been looked at

    # -- checkpointing -----------------------------------------------------------------------------
    def state_dict(self, with_history: bool = False) -> dict:
        """The loop's state. ``"rows"`` counts the rows of ``history.jsonl`` that are this state's; the rows
        themselves come with it only ``with_history`` (a state kept apart from the run directory, as a
        TorchRL trainer's checkpoint file); ``"theta"``: the deployed θ itself, so the policy can be rebuilt
        without the searcher (COMO-CMA-ES's state is a replay of its ask/tells from θ₀, which the checkpoint
        does not keep); resuming does not read it."""
        extra = {"history": self.history} if with_history else {}
        return {**extra, "theta": self.searcher.theta.detach().cpu(), "searcher": self.searcher.state_dict(),
                "problem": self.problem.state_dict(), "rows": len(self.history), "clouds": self.clouds,
                "initial_eval": self.initial_eval, "elapsed": self.elapsed, "config_key": self.config_key,
                "extra": self.extra, **self._resume_point}

    def load_state_dict(self, state: dict) -> None:
        """Restores :meth:`state_dict`'s state (its rows from ``history.jsonl`` unless it holds them, as a
        state saved ``with_history`` or a checkpoint from before that file did)."""
        self.searcher.load_state_dict(state["searcher"])
        self.problem.load_state_dict(state["problem"])
        self.history = state["history"] if "history" in state else self._rows.read(state["rows"])
        self.clouds = state["clouds"]
        self.initial_eval, self.elapsed = state["initial_eval"], state["elapsed"]
        self.extra = state.get("extra", {})
        self._ahead, self._resume_point = None, {}
        self._csv = AppendedCsv(self._csv.path, CSV_FIELDS)  # another history: the next write rewrites the file
        self._rows = JsonLines(self._rows.path)

    def save(self) -> None:
        atomic_save(self.state_dict(), self.ckpt_path)

    def resume(self) -> bool:
        """Loads ``checkpoint.pt`` if present (once per loop; later calls return the same answer), and makes
        ``history.jsonl`` and ``metrics.csv`` hold its rows: a run killed after an iteration's lines but
        before its checkpoint (or during a line) resumes with neither a gap nor a row twice.

        Returns whether a checkpoint was loaded.
        """
        if self._resumed is not None:
            return self._resumed
        if not self.ckpt_path.is_file():
            self._resumed = False
            return False
        state = load_checkpoint(self.ckpt_path, config_key=self.config_key)
        self.load_state_dict(state)
        self._record_rows()
        log.info("ES run resumes after iteration %d from %s", self.searcher.iteration, self.ckpt_path)
        self._resumed = True
        return True

    # -- the protocol: ask, tell -------------------------------------------------------------------
    def done(self, iterations: int) -> bool:
        """Whether a run of ``iterations`` iterations is complete (resumes first)."""
        self.resume()
        return self.searcher.iteration >= iterations

    def ask(self, iterations: int) -> Population:
        """The next population of a run of ``iterations``, evaluated in the S-MDP; pass it to :meth:`tell`.

        The first call resumes (once) and evaluates θ₀ in the real env (once per run)."""
        if self._pending is not None:
            raise RuntimeError("the last population asked for was not told yet: tell() it first")
        if self.done(iterations):
            raise RuntimeError(f"the run already has {self.searcher.iteration} of {iterations} iterations")
        self.iterations = iterations
        if self.initial_eval is None:
            self.initial_eval = self._real_eval(self.searcher.theta)
        if self._ahead is not None and self._ahead[0].iteration == self.searcher.iteration:
            # evaluated by the last tell: its clock starts now, less the time that evaluation took
            ahead, ahead_s = self._ahead
            self._pending = dataclasses.replace(ahead, started=time.perf_counter() - ahead_s)
            self._ahead, self._resume_point = None, {}
            return self._pending
        started = time.perf_counter()
        candidates = self.searcher.ask()
        self._pending = Population(self.searcher.iteration, candidates, self.problem.evaluate(candidates), started)
        return self._pending

    def tell(self, objectives: dict[str, torch.Tensor]) -> dict:
        """Updates θ from the asked population's ``objectives`` (``J_r``, ``J_q``, … per candidate, as
        :meth:`ask` gave them), evaluates θ, records and checkpoints the iteration; returns its row.

        Before the last iteration of the run, where the problem can (``SMDPProblem.merges_theta``), it also asks
        for the next population and evaluates it in the same rollout as θ; the next :meth:`ask` returns it."""
        if self._pending is None:
            raise RuntimeError("nothing to tell: ask() for a population first")
        asked, self._pending = self._pending, None
        it, iterations = asked.iteration, self.iterations
        info = self.searcher.tell(*(objectives[k] for k in self.searcher.objectives))
        for key in ("J_r", "J_q"):  # the population's model return and J^q, whatever the searcher was told
            finite = objectives[key][torch.isfinite(objectives[key])]
            if f"{key}_mean" not in info and finite.numel():
                info.update({f"{key}_mean": float(finite.mean()), f"{key}_max": float(finite.max())})
        theta = self.searcher.theta
        cloud_due = it % self.cloud_every == 0 or it + 1 == iterations
        front = self.searcher.front() if cloud_due else None  # multi-objective searchers: their current front
        ahead, resume_point, ahead_s = None, None, 0.0
        if it + 1 < (iterations or 0) and getattr(self.problem, "merges_theta", False):
            # θ's diagnostic rollouts ride in the next population's (SMDPProblem.evaluate_with_theta: the same
            # bits as θ's alone, then the population's); the checkpoint keeps the states from before the
            # population was drawn, so a resumed run draws and evaluates it again, to the same numbers
            t0 = time.perf_counter()
            resume_point = {"searcher": self.searcher.state_dict()}
            candidates = self.searcher.ask()
            next_objectives, model = self.problem.evaluate_with_theta(
                candidates, theta, after_theta_draws=lambda: resume_point.update(problem=self.problem.state_dict()))
            ahead_s = time.perf_counter() - t0
            ahead = Population(self.searcher.iteration, candidates, next_objectives, t0)
        else:
            model = self.problem.evaluate_theta(theta)
        row = {k: info.get(k) for k in CSV_FIELDS if k in info}
        row.update(iteration=it + 1, model_return=model["J_r"], model_score=float(self.score(model["J_r"])),
                   model_J_q=model["J_q"], model_length=model["length"], eval_return=None, eval_score=None,
                   eval_score_std=None, eval_length=None)
        if "J_r_lcb" in objectives:
            row["J_r_lcb_mean"] = float(objectives["J_r_lcb"][torch.isfinite(objectives["J_r_lcb"])].mean())
        if "J_r_lcb" in model:  # θ's member-wise returns (problem.diag_starts)
            row.update(model_return_member_min=model["J_r_member_min"], model_return_member_max=model[
                "J_r_member_max"], model_return_member_std=model["J_r_member_std"], model_return_lcb=model["J_r_lcb"])
        if (it + 1) % self.eval_every == 0 or it + 1 == iterations:
            ev = self._real_eval(theta)
            row.update(eval_return=float(sum(ev["returns"]) / len(ev["returns"])), eval_score=ev["score_mean"],
                       eval_score_std=ev["score_std"], eval_length=mean_length(ev))
        if cloud_due:
            cloud = {"iteration": it + 1, "J_r": objectives["J_r"].tolist(), "J_q": objectives["J_q"].tolist(),
                     "theta_J_r": model["J_r"], "theta_J_q": model["J_q"]}
            if front is not None:
                cloud.update(front_J_r=front["J_r"].tolist(), front_J_q=front["J_q"].tolist())
            self.clouds.append(cloud)
        self.elapsed += time.perf_counter() - asked.started - ahead_s  # the next population's time is its own
        row["wall_time_s"] = self.elapsed
        self.history.append(row)
        self._record_rows()  # the row's lines first, then the checkpoint that counts them
        if ahead is not None:  # the next ask() returns it
            self._ahead, self._resume_point = (ahead, ahead_s), resume_point
        self.save()
        if self.log is not None:
            self.log({k: v for k, v in row.items() if v is not None}, it + 1)
        return row

    # -- in a loop ---------------------------------------------------------------------------------
    def step(self, iterations: int) -> dict:
        """One iteration of a run of ``iterations``: ``tell(ask(iterations))``; returns its row."""
        return self.tell(self.ask(iterations).objectives)

    def run(self, iterations: int) -> list[dict]:
        """Runs (or continues) until ``iterations`` iterations are done; returns the history.

        The progress bar shows iterations with α, the model score of θ and the last real score; when
        stderr is not a terminal (nohup, Slurm), the same appears as one log line per ~5 % of the run
        instead of carriage-return frames."""
        if self.done(iterations) and self.initial_eval is None:  # algo=bc: no iteration, θ₀ still scored
            self.initial_eval = self._real_eval(self.searcher.theta)
        tty = show_bars(self.progress)
        bar = tqdm(total=iterations, initial=min(self.searcher.iteration, iterations), disable=not tty,
                   desc=self.name, unit="it", dynamic_ncols=True)
        every = max(1, iterations // 20)
        try:
            while not self.done(iterations):
                row = self.step(iterations)
                stats = {"α": f"{row['alpha']:.2f}" if row.get("alpha") is not None else "-",
                         "model": f"{row['model_score']:.1f}",
                         "real": "-" if row["eval_score"] is None else f"{row['eval_score']:.1f}"}
                bar.update(1)
                bar.set_postfix(stats)
                if self.progress and not tty and (row["iteration"] % every == 0 or row["iteration"] == iterations):
                    log.info("%s iteration %d/%d: %s (%.0f s)", self.name, row["iteration"], iterations,
                             ", ".join(f"{k} {v}" for k, v in stats.items()), row["wall_time_s"])
        finally:
            bar.close()  # before anything else is printed: no summary glued to the bar's line
        return self.history

    def _real_eval(self, theta: torch.Tensor) -> dict:
        self.policy.load_flat_parameters(theta)
        return self.evaluate_real(self.policy)

    def _record_rows(self) -> None:
        self._rows.sync(self.history)
        self._csv.sync(self.history)


@dataclasses.dataclass(frozen=True)
class Population:
    """One ES iteration's candidates and their S-MDP objectives, as :meth:`ESLoop.ask` gives them.

    Attributes:
        iteration: the iteration it belongs to (0-based: the searcher's count when asked).
        candidates: ``[2N, d]`` parameter vectors.
        objectives: ``{"J_r", "J_q", "J_pen", "length", …}``, one value per candidate.
        started: ``time.perf_counter()`` when it was asked, less the seconds its evaluation took where the
            previous :meth:`ESLoop.tell` evaluated it beside θ (the iteration's wall time starts there).
    """

    iteration: int
    candidates: torch.Tensor
    objectives: dict
    started: float
