"""A run's ``summary.json``: :class:`RunSummary`, written by ``examples/bies.py`` and ``examples/mopo.py`` and
read by the results tables (:func:`torchrl_bies.evaluation.results.collect_runs`).

One record for both kinds of run: an ES run (``bies.py``: every search method, ``bc`` included) fills the
search's fields, a MOPO/MBPO run (``mopo.py``) its ``horizon``, ``penalty`` and ``wall_time_s``. A field a
summary does not have, because the run is of the other kind or older than the field, is :data:`UNRECORDED`
and is left out of its JSON, so a summary read back writes the same keys and values it was read from; a
field that is there but ``null`` (a NaN, or a run without BC's ``bc_score``) is ``None``.

Example:
    >>> s = RunSummary(env="hopper", level="medium", algo="mopo", seed=0, final_score=31.5, horizon=5)
    >>> print(s.to_json())
    {
     "env": "hopper",
     "level": "medium",
     "algo": "mopo",
     "seed": 0,
     "final_score": 31.5,
     "horizon": 5
    }
    >>> RunSummary.from_json(s.to_json()) == s, s.best_score
    (True, UNRECORDED)
    >>> RunSummary.from_json('{"env": "hopper", "level": "medium", "algo": "bies", "seed": "0", "final_score": 1}')
    Traceback (most recent call last):
    ValueError: summary.json: seed is str ('0'), expected int
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import typing
from pathlib import Path

from torchrl_bies.checkpoint import atomic_write_text, json_text

__all__ = ["RunSummary", "UNRECORDED"]


class _Unrecorded:
    """The value of a field a summary does not have (:data:`UNRECORDED`); false, like a missing key."""

    def __repr__(self) -> str:
        return "UNRECORDED"

    def __bool__(self) -> bool:
        return False


#: a field the summary does not have (an older run's, or one of the other kind of run)
UNRECORDED: typing.Any = _Unrecorded()


def _optional():
    return dataclasses.field(default=UNRECORDED)


@dataclasses.dataclass(kw_only=True)
class RunSummary:
    """A finished run's facts, the fields in ``summary.json``'s order (an ES run's; a MOPO run's follow).

    Only ``env``, ``level``, ``algo``, ``seed`` and ``final_score`` are required; every other field may be
    :data:`UNRECORDED`. Scores are normalised (0 random, 100 expert); ``None`` where the value was not finite.
    """

    env: str
    level: str
    algo: str  #: the method's name (``algo.name``, ``_no_bc`` added without BC; ``mopo``/``mbpo``)
    seed: int
    dataset: str = _optional()
    data_digest: str = _optional()
    data_sha256: str = _optional()
    machine: str = _optional()  #: :func:`~torchrl_bies.runtime.provenance`
    versions: dict = _optional()
    ref_source: str = _optional()
    dataset_score: float | None = _optional()
    initial_score: float | None = _optional()  #: θ₀'s real score (BC's, for the BC-initialised methods)
    bc_score: float | None = _optional()  #: ``None``: the method has no BC
    final_score: float | None
    final_score_std: float | None = _optional()
    best_score: float | None = _optional()
    final_length: float | None = _optional()  #: the final θ's mean real episode length
    model_return: float | None = _optional()  #: the final θ's S-MDP return
    model_score: float | None = _optional()
    alpha_mean: float | None = _optional()
    alpha_min: float | None = _optional()
    alpha_max: float | None = _optional()
    alpha_q25: float | None = _optional()
    alpha_q75: float | None = _optional()
    alpha_iqr: float | None = _optional()
    iterations: int = _optional()
    smdp_cache_hit: bool = _optional()
    bc: dict | None = _optional()  #: behaviour cloning's report
    times: dict = _optional()  #: wall time per stage (``data_s``, ``smdp_s``, ``bc_s``, ``es_s``)
    es_wall_time_s: float | None = _optional()
    threads: int = _optional()
    deployed_uncertainty_stop: dict | None = _optional()  #: :func:`~torchrl_bies.deploy.uncertainty_stop`
    weight_trend: dict = _optional()  #: :func:`~torchrl_bies.evaluation.tradeoff.weight_trend`
    #: :func:`~torchrl_bies.evaluation.results.group_config_key` of the run's config: its group, in an archive too
    config_key: str = _optional()
    horizon: int = _optional()  #: MOPO's rollout length h
    penalty: float | None = _optional()  #: MOPO's λ
    wall_time_s: float | None = _optional()  #: MOPO's training time
    budget: dict = _optional()  #: MOPO's budget, its fractions of MOPO's own (``trainers.mopo.budget_of``)

    @classmethod
    def from_search(cls, history: list[dict], start: dict, *, start_length: float | None, bc_enabled: bool,
                    **facts) -> RunSummary:
        """The summary of an ES run (``examples/bies.py``) from its metrics rows ``history`` (``ESLoop``'s) and
        θ₀'s real evaluation ``start`` (``score_mean``, ``score_std``); ``start_length``: θ₀'s mean episode
        length, the final length of a run that never evaluated again; ``bc_enabled``: θ₀ is behaviour-cloned.
        ``facts``: the fields the rows do not tell (``env``, ``dataset``, ``times``, ``threads``, …).

        >>> rows = [{"eval_score": None, "eval_score_std": None, "alpha": 0.4, "model_return": 900.0,
        ...          "model_score": 30.0, "wall_time_s": 5.0},
        ...         {"eval_score": 50.0, "eval_score_std": 2.0, "eval_length": 700.0, "alpha": 0.6,
        ...          "model_return": 1000.0, "model_score": 33.0, "wall_time_s": 9.0}]
        >>> s = RunSummary.from_search(rows, {"score_mean": 40.0, "score_std": 1.0}, start_length=500.0,
        ...                            bc_enabled=True, env="hopper", level="medium", algo="bies", seed=0)
        >>> s.final_score, s.best_score, s.final_length, round(s.alpha_iqr, 6), s.iterations, s.es_wall_time_s
        (50.0, 50.0, 700.0, 0.1, 2, 9.0)
        """
        import torch

        from torchrl_bies.deploy import uncertainty_stop
        from torchrl_bies.evaluation.tradeoff import weight_trend

        evals = [(h["eval_score"], h["eval_score_std"]) for h in history if h["eval_score"] is not None] \
            or [(start["score_mean"], start["score_std"])]
        alphas = torch.tensor([h["alpha"] for h in history] or [float("nan")], dtype=torch.float64)
        alpha_q = torch.quantile(alphas, torch.tensor([0.25, 0.75], dtype=torch.float64)).tolist()
        last = history[-1] if history else {"model_return": float("nan"), "model_score": float("nan"),
                                            "wall_time_s": 0.0}
        return cls(
            **facts, initial_score=start["score_mean"], bc_score=start["score_mean"] if bc_enabled else None,
            final_score=evals[-1][0], final_score_std=evals[-1][1], best_score=max(e[0] for e in evals),
            # the final θ's mean real episode length (1000 on hopper/walker2d: it never fell; halfcheetah: always)
            final_length=next((h.get("eval_length") for h in reversed(history) if h["eval_score"] is not None),
                              start_length),
            model_return=last["model_return"], model_score=last["model_score"],
            alpha_mean=float(alphas.mean()), alpha_min=float(alphas.min()), alpha_max=float(alphas.max()),
            alpha_q25=alpha_q[0], alpha_q75=alpha_q[1], alpha_iqr=alpha_q[1] - alpha_q[0],
            iterations=len(history), es_wall_time_s=last["wall_time_s"],
            # a model-only deployment rule, reported beside the final θ (never used to choose anything)
            deployed_uncertainty_stop=uncertainty_stop(history, start["score_mean"]),
            # the weight's medians over the first and last 20 iterations (α; and λ for weighting=constrained)
            weight_trend=weight_trend(history))

    # -- JSON ----------------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The recorded fields, in order (:data:`UNRECORDED` ones left out)."""
        return {f.name: v for f in dataclasses.fields(self) if (v := getattr(self, f.name)) is not UNRECORDED}

    def to_json(self) -> str:
        """``summary.json``'s text: strict JSON, a non-finite number as ``null``."""
        return json_text(self.to_dict())

    def write(self, path: str | os.PathLike) -> None:
        """Writes :meth:`to_json` to ``path``, atomically."""
        atomic_write_text(self.to_json(), path)

    @classmethod
    def from_json(cls, text: str, source: str | os.PathLike = "summary.json") -> RunSummary:
        """Reads ``summary.json``'s text (``source``: the file, for the messages). A key the summary lacks is
        :data:`UNRECORDED` (runs older than the field), but a key no summary has, a value of another type than
        its field's, or a missing required key (``env``, ``level``, ``algo``, ``seed``, ``final_score``) raises
        ``ValueError`` naming the file and the key."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"corrupt summary file {source}: {err}") from None
        if not isinstance(data, dict):
            raise ValueError(f"{source}: a summary is a JSON object, not {type(data).__name__}")
        types = _field_types()
        if unknown := [k for k in data if k not in types]:
            raise ValueError(f"{source}: unknown key(s) {', '.join(map(repr, unknown))} (a summary has "
                             f"{', '.join(types)})")
        if missing := [f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING
                       and f.name not in data]:
            raise ValueError(f"{source}: no {', '.join(missing)}")
        for key, value in data.items():
            allowed = types[key]
            if not isinstance(value, allowed) or (isinstance(value, bool) and bool not in allowed):
                names = " or ".join("null" if t is type(None) else t.__name__ for t in allowed if t is not int
                                    or float not in allowed)
                raise ValueError(f"{source}: {key} is {type(value).__name__} ({value!r}), expected {names}")
        return cls(**data)

    @classmethod
    def read(cls, path: str | os.PathLike) -> RunSummary:
        """:meth:`from_json` of the file ``path``."""
        return cls.from_json(Path(path).read_text(), source=path)

    # -- the console table ---------------------------------------------------------------------------
    def table(self) -> str:
        """An ES run's result as ``examples/bies.py`` prints it at the end: start (BC) score, final and best
        scores, the deployed θ's, θ's model return, α and its trend, wall time per stage.

        >>> rows = [{"eval_score": 50.0, "eval_score_std": 2.0, "alpha": 0.5, "model_return": 1000.0,
        ...          "model_score": 33.0, "wall_time_s": 9.0}]
        >>> s = RunSummary.from_search(rows, {"score_mean": 40.0, "score_std": 1.0}, start_length=None,
        ...                            bc_enabled=True, env="hopper", level="medium", algo="bies", seed=0,
        ...                            times={"data_s": 1.0, "es_s": 9.0})
        >>> print(s.table())
        BC score                     40.0
        final score                  50.0 ± 2.0
        best score                   50.0
        model return (θ)             1000.0 (score 33.0)
        alpha mean [min, max] (IQR)  0.50 [0.50, 0.50] (0.00)
        wall time                    data 1s, es 9s
        """
        rows = [("BC score" if self.bc_score is not None else "initial score", f"{self.initial_score:.1f}"),
                ("final score", f"{self.final_score:.1f} ± {self.final_score_std:.1f}"),
                ("best score", f"{self.best_score:.1f}"),
                *([("deployed (uncertainty_stop)", f"{dep['score']:.1f} (θ of iteration {dep['iteration']})")]
                  if (dep := self.deployed_uncertainty_stop) else []),
                ("model return (θ)", f"{self.model_return:.1f} (score {self.model_score:.1f})"),
                ("alpha mean [min, max] (IQR)", "–" if not _finite(self.alpha_mean) else
                 f"{self.alpha_mean:.2f} [{self.alpha_min:.2f}, {self.alpha_max:.2f}] ({self.alpha_iqr:.2f})"),
                *([("weight, first → last 20 iterations", _trend_text(self.weight_trend))]
                  if self.weight_trend and self.weight_trend["alpha_first"] is not None else []),
                ("wall time", ", ".join(f"{k[:-2]} {v:.0f}s" for k, v in self.times.items()))]
        width = max(len(k) for k, _ in rows)
        return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value)


def _trend_text(trend: dict) -> str:
    """``α 0.47 → 0.81`` (and ``, λ 1.00 → 0.00`` for the constrained weight): medians of the first and last 20."""
    text = f"α {trend['alpha_first']:.2f} → {trend['alpha_last']:.2f}"
    if trend["multiplier_first"] is not None:
        text += f", λ {trend['multiplier_first']:.2f} → {trend['multiplier_last']:.2f}"
    return text


def _field_types() -> dict[str, tuple[type, ...]]:
    """``{field: the types its JSON value may have}``: a float field takes a JSON integer too."""
    hints = typing.get_type_hints(RunSummary)
    types = {}
    for f in dataclasses.fields(RunSummary):
        allowed = typing.get_args(hints[f.name]) or (hints[f.name],)
        types[f.name] = tuple(dict.fromkeys(t for a in allowed for t in ((int, float) if a is float else (a,))))
    return types
