"""A run's identity from its config: what names its directory (:func:`run_tag`, the ``run_tag`` resolver of
``hydra.run.dir``), what a checkpoint must match to resume (:func:`run_config_key`) and what a run's results
are grouped by (:func:`group_config_key`, :func:`method_name`).

One list says which config entries change no result, :data:`RESULT_NEUTRAL`; the others derive from it: what
a run may change on resuming (:data:`RESUMABLE_CHANGES`, its budget too), what its directory's tag ignores
(:data:`RUN_DIR_IGNORED`, Hydra's own options too) and what a group ignores (:data:`GROUP_IGNORED`, the seed
and task too). A config's ``hydra.job.config.override_dirname.exclude_keys`` (the sweep subdirectory's name,
and so ``run_tag``'s input) may drop only entries of :data:`RUN_DIR_IGNORED` (``tests/test_run_identity.py``);
it keeps the others so that two jobs of one sweep never share a directory.

The scripts register the resolver themselves (:func:`register_resolvers`, at import, before ``@hydra.main``
resolves ``hydra.run.dir``); importing this module registers nothing.
"""
from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from torchrl_bies.models.trainer import holdout_unit, omit_original_values

__all__ = ["RESULT_NEUTRAL", "RESUMABLE_CHANGES", "RUN_DIR_NAMED", "RUN_DIR_IGNORED", "GROUP_IGNORED", "run_tag", "sweep_subdir",
           "SWEEP_NAME_BYTES",
           "register_resolvers", "run_config_key", "group_config_key", "method_name"]

#: config entries that change no result of a run (dotted keys, their sub-keys too): the one list of them
#: (``device``, ``threads``, ``parallel``: float rounding only; ``model.snapshots``: other budgets' S-MDPs saved beside)
RESULT_NEUTRAL = ("progress", "resume", "device", "logger", "threads", "parallel", "model.snapshots")

#: config entries that may change between a run and its resumption: those changing no result, and its budget
RESUMABLE_CHANGES = RESULT_NEUTRAL + ("algo.iterations", "mopo.epochs")


#: config choices the run directory already names (exact keys: ``algo.sigma`` still counts)
RUN_DIR_NAMED = ("env", "data", "algo", "seed")
#: overrides (and their sub-keys) the run directory's tag ignores: a resumption's changes and Hydra's options
RUN_DIR_IGNORED = RESUMABLE_CHANGES + ("hydra",)


def run_tag(override_dirname: str) -> str:
    """The run directory's suffix: empty for the defaults, else ``-`` and a hash of the overrides that
    change results (:data:`RUN_DIR_NAMED`, :data:`RUN_DIR_IGNORED` and its sub-keys excepted), so that ``model=tiny`` or
    ``+experiment=quick`` never land in (and get refused by) the default run's directory.

    Used as ``${run_tag:${hydra:job.override_dirname}}`` in ``hydra.run.dir``.

    >>> run_tag("env=hopper,seed=1,logger=wandb"), run_tag("algo.iterations=200,progress=false")
    ('', '')
    >>> run_tag("+experiment=quick,model=tiny") == run_tag("model=tiny,+experiment=quick") != ""
    True
    """
    import hashlib
    import re

    items = re.findall(r"((?:[^,\[\]]|\[[^\]]*\])+)", override_dirname or "")
    kept = []
    for item in items:
        key = item.split("=", 1)[0].lstrip("+~")
        if key not in RUN_DIR_NAMED and not any(key == k or key.startswith(k + ".") for k in RUN_DIR_IGNORED):
            kept.append(item)
    if not kept:
        return ""
    return "-" + hashlib.sha1(",".join(sorted(kept)).encode()).hexdigest()[:8]


#: the longest sweep subdirectory name kept as it is, in bytes (file systems allow 255 per name)
SWEEP_NAME_BYTES = 200


def sweep_subdir(override_dirname: str) -> str:
    """A multirun job's subdirectory: Hydra's ``override_dirname`` (``algo.sigma=0.05,seed=1``) while it is
    at most :data:`SWEEP_NAME_BYTES` long, else its first characters and a hash of all of it, so a job with
    many overrides still gets a name the file system takes (not ``File name too long``), the same one on
    every rerun. Used as ``${sweep_subdir:${hydra:job.override_dirname}}`` in ``hydra.sweep.subdir``.

    >>> sweep_subdir("algo=bies,seed=1")
    'algo=bies,seed=1'
    >>> long = ",".join(f"algo.key{i}=0.{i:04d}" for i in range(40))
    >>> name = sweep_subdir(long)
    >>> len(name.encode()) <= SWEEP_NAME_BYTES, name == sweep_subdir(long), name.startswith("algo.key0=0.0000,")
    (True, True, True)
    """
    import hashlib

    text = override_dirname or ""
    if len(text.encode()) <= SWEEP_NAME_BYTES:
        return text
    digest = "-" + hashlib.sha1(text.encode()).hexdigest()[:12]
    head = text.encode()[:SWEEP_NAME_BYTES - len(digest)].decode(errors="ignore")
    return head + digest


def register_resolvers() -> None:
    """Registers the resolvers the configs' ``hydra.run.dir`` (``run_tag``) and ``hydra.sweep.subdir``
    (``sweep_subdir``) use (idempotent)."""
    if not OmegaConf.has_resolver("run_tag"):
        OmegaConf.register_new_resolver("run_tag", run_tag)
    if not OmegaConf.has_resolver("sweep_subdir"):
        OmegaConf.register_new_resolver("sweep_subdir", sweep_subdir)


def run_config_key(cfg: DictConfig, ignore: tuple[str, ...] = RESUMABLE_CHANGES) -> str:
    """A hash of the resolved config without the entries ``ignore`` names (dotted keys; by default
    :data:`RESUMABLE_CHANGES`: a checkpoint only resumes its own run).

    ``model.train.holdout_unit`` does not enter when it resolves to ``rows`` for the data source, nor do the
    other training options at the value they had before they existed (a constant learning rate, ...:
    ``omit_original_values``), so the runs of that time still resume.
    """
    import hashlib
    import json

    c = OmegaConf.to_container(cfg, resolve=True)
    train = c.get("model", {}).get("train", {})
    if "holdout_unit" in train:
        source = c.get("data", {}).get("source", "generated")
        if holdout_unit(train["holdout_unit"], source) == "rows":
            train.pop("holdout_unit")
    if train:
        c["model"]["train"] = omit_original_values(train)
    for key in ignore:
        *parents, leaf = key.split(".")
        node = c
        for p in parents:
            node = node.get(p, {})
        node.pop(leaf, None)
    return hashlib.sha1(json.dumps(c, sort_keys=True, default=str).encode()).hexdigest()[:16]


#: config entries a run's group ignores (dotted keys): its seed (what a group's runs differ by), its task
#: (``env``, ``data.level``: the table's row, beside the dataset id) and the entries that change no result
GROUP_IGNORED = ("seed", "env", "data.level") + RESULT_NEUTRAL + ("model.cache",)


def group_config_key(cfg) -> str:
    """The configuration a run's seed is one of: :func:`run_config_key` of ``cfg``
    without :data:`GROUP_IGNORED`, so the seeds of a method share it, on every task, and a quick preset or
    ``model=tiny`` does not. ``algo.name`` enters as :func:`method_name`, so ``algo=bies algo/bc=none`` and
    ``algo=bies_no_bc``, the same config under two names, are one group.

    >>> cfg = OmegaConf.create({"seed": 0, "env": {"name": "hopper"}, "data": {"level": "medium"},
    ...                         "model": {"ensemble": {"hidden": [200, 200]}}, "device": "cpu"})
    >>> other_seed_task = OmegaConf.merge(cfg, {"seed": 1, "env": {"name": "walker2d"}, "device": "cuda"})
    >>> tiny = OmegaConf.merge(cfg, {"model": {"ensemble": {"hidden": [64, 64]}}})
    >>> group_config_key(cfg) == group_config_key(other_seed_task) != group_config_key(tiny)
    True
    """
    algo = cfg.get("algo") if isinstance(cfg, DictConfig) else None
    if algo is not None and {"name", "bc", "searcher"} <= set(algo.keys()):
        cfg = OmegaConf.merge(cfg, {"algo": {"name": method_name(algo)}})
    return run_config_key(cfg, ignore=GROUP_IGNORED)


def method_name(cfg: DictConfig) -> str:
    """The name a run's results are grouped under: ``algo.name``, with ``_no_bc`` added when a swap of
    ``algo/bc=none`` turned behaviour cloning off in a method whose name does not say so.

    >>> method_name(OmegaConf.create({"name": "bies", "searcher": "bies", "bc": {"enabled": False}}))
    'bies_no_bc'
    >>> method_name(OmegaConf.create({"name": "bies_no_bc", "searcher": "bies", "bc": {"enabled": False}}))
    'bies_no_bc'
    """
    if cfg.bc.enabled or cfg.name.endswith("_no_bc") or cfg.searcher == "bc":
        return cfg.name
    return f"{cfg.name}_no_bc"
