"""Where the project keeps generated data, trained models and behaviour runs, and where it finds trained
models it did not make.

The root is ``$TORCHRL_BIES_DATA`` when set, else ``$XDG_CACHE_HOME/torchrl_bies``
(``~/.cache/torchrl_bies``). The read-only model stores searched after the root's model cache are
``$TORCHRL_BIES_MODEL_STORE`` when set, else a source checkout's ``artifacts/smdp`` (:func:`model_stores`).

Example:
    >>> import os
    >>> os.environ["TORCHRL_BIES_DATA"] = "/tmp/tb_root"
    >>> str(data_root())
    '/tmp/tb_root'
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["data_root", "ROOT_ENV_VAR", "model_stores", "STORE_ENV_VAR", "CHECKOUT_STORE"]

ROOT_ENV_VAR = "TORCHRL_BIES_DATA"

#: the setting of the read-only model stores: folders (``os.pathsep``-separated) laid out like
#: ``<data root>/models``, or ``none``
STORE_ENV_VAR = "TORCHRL_BIES_MODEL_STORE"

#: the model store used when :data:`STORE_ENV_VAR` is unset: the trained S-MDPs a source checkout ships
#: (an installed wheel has none)
CHECKOUT_STORE = Path(__file__).resolve().parents[2] / "artifacts" / "smdp"


def data_root(root: str | os.PathLike | None = None) -> Path:
    """Resolves the data root, as an absolute path: the argument, else ``$TORCHRL_BIES_DATA`` (an empty value
    counts as unset), else the user cache. A relative root is taken from the working directory *now*,
    so later ``chdir`` (Hydra, workers) cannot double it."""
    if root is None or str(root) == "":
        root = os.environ.get(ROOT_ENV_VAR) or None
    if root is None:
        cache = os.environ.get("XDG_CACHE_HOME", os.path.join(os.path.expanduser("~"), ".cache"))
        root = os.path.join(cache, "torchrl_bies")
    return Path(root).expanduser().absolute()


def model_stores(setting: str | None = None) -> list[Path]:
    """The read-only model stores, in search order (a trained S-MDP found in one is loaded, not trained): the
    folders ``setting`` lists (default ``$TORCHRL_BIES_MODEL_STORE``; ``os.pathsep``-separated; ``none`` lists
    none), or, when it is unset or empty, :data:`CHECKOUT_STORE` if it exists.

    >>> import os
    >>> [str(p) for p in model_stores(os.pathsep.join(["/shared/smdp", "/tmp/mine"]))]
    ['/shared/smdp', '/tmp/mine']
    >>> model_stores("none")
    []
    >>> model_stores("") == ([CHECKOUT_STORE] if CHECKOUT_STORE.is_dir() else [])
    True
    """
    setting = os.environ.get(STORE_ENV_VAR, "") if setting is None else setting
    if setting.strip().lower() == "none":
        return []
    if not setting.strip():
        return [CHECKOUT_STORE] if CHECKOUT_STORE.is_dir() else []
    return [Path(p).expanduser() for p in setting.split(os.pathsep) if p]


# a relative $TORCHRL_BIES_DATA means relative to where the process started, whatever chdir comes later
if os.environ.get(ROOT_ENV_VAR):
    os.environ[ROOT_ENV_VAR] = str(Path(os.environ[ROOT_ENV_VAR]).expanduser().absolute())
