"""Where the project keeps generated data, trained models and behaviour runs.

The root is ``$TORCHRL_BIES_DATA`` when set, else ``$XDG_CACHE_HOME/torchrl_bies``
(``~/.cache/torchrl_bies``).

Example:
    >>> import os
    >>> os.environ["TORCHRL_BIES_DATA"] = "/tmp/tb_root"
    >>> str(data_root())
    '/tmp/tb_root'
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["data_root", "ROOT_ENV_VAR"]

ROOT_ENV_VAR = "TORCHRL_BIES_DATA"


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


# a relative $TORCHRL_BIES_DATA means relative to where the process started, whatever chdir comes later
if os.environ.get(ROOT_ENV_VAR):
    os.environ[ROOT_ENV_VAR] = str(Path(os.environ[ROOT_ENV_VAR]).expanduser().absolute())
