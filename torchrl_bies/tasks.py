"""The tasks the project knows: environments (and making them, MuJoCo's warnings as Python warnings),
their dims and action bounds, dataset levels, D4RL reference returns. A ground-floor module: it imports
nothing of the package, and data, behaviour policies, models, envs and evaluation all read it.

Example:
    >>> gym_id("hopper")
    'Hopper-v5'
    >>> round(normalized_score("hopper", 3234.3), 1)
    100.0
"""
from __future__ import annotations

import contextlib
import warnings

__all__ = [
    "ENVS",
    "EPISODE_STEPS",
    "LEVELS",
    "COMPOSITE_LEVELS",
    "D4RL_REF_SCORES",
    "gym_id",
    "gym_make",
    "mujoco_warnings",
    "MujocoWarning",
    "check_env",
    "check_level",
    "normalized_score",
    "action_bounds",
    "check_dims",
    "DIMS",
    "BASE_LEVELS",
]

#: short name -> Gymnasium MuJoCo v5 id
ENVS: dict[str, str] = {
    "hopper": "Hopper-v5",
    "halfcheetah": "HalfCheetah-v5",
    "walker2d": "Walker2d-v5",
}

#: (observation dim, action dim) of each env's Gymnasium v5 spaces (D4RL's are the same)
DIMS: dict[str, tuple[int, int]] = {
    "hopper": (11, 3),
    "halfcheetah": (17, 6),
    "walker2d": (17, 6),
}

#: the episode length of every task (Gymnasium's ``TimeLimit`` for the MuJoCo v5 tasks, D4RL's episodes)
EPISODE_STEPS = 1000
#: levels collected directly from one behaviour (D4RL protocol)
BASE_LEVELS = ("random", "medium", "medium-replay", "expert")
#: levels made by concatenating base levels (D4RL's medium-expert; the paper's mixed)
COMPOSITE_LEVELS: dict[str, tuple[str, ...]] = {
    "medium-expert": ("medium", "expert"),
    "mixed": ("random", "medium", "expert"),
}
LEVELS = BASE_LEVELS + tuple(COMPOSITE_LEVELS)

#: D4RL's reference returns (random policy, expert policy), d4rl/infos.py
D4RL_REF_SCORES: dict[str, tuple[float, float]] = {
    "hopper": (-20.272305, 3234.3),
    "halfcheetah": (-280.178953, 12135.0),
    "walker2d": (1.629008, 4592.3),
}


def check_env(env: str) -> str:
    """Returns ``env`` if known, else raises a one-line error naming the valid choices."""
    if env not in ENVS:
        raise ValueError(f"unknown env {env!r}; valid choices: {', '.join(ENVS)}")
    return env


def check_level(level: str) -> str:
    """Returns ``level`` if known, else raises a one-line error naming the valid choices."""
    if level not in LEVELS:
        raise ValueError(f"unknown level {level!r}; valid choices: {', '.join(LEVELS)}")
    return level


def check_dims(env: str, obs_dim: int, act_dim: int, what: str) -> None:
    """Raises a one-line ``ValueError`` when ``what`` (a dataset) does not fit ``env``'s spaces."""
    want = DIMS[check_env(env)]
    if (obs_dim, act_dim) != want:
        fits = [name for name, dims in DIMS.items() if dims == (obs_dim, act_dim)]
        hint = f" (it fits {', '.join(fits)})" if fits else ""
        raise ValueError(f"{what} has observations of dim {obs_dim} and actions of dim {act_dim}, but {env} needs "
                         f"{want[0]} and {want[1]}{hint}: choose the matching env=")


def gym_id(env: str) -> str:
    """Gymnasium id of a short env name (``hopper`` -> ``Hopper-v5``)."""
    return ENVS[check_env(env)]


class MujocoWarning(UserWarning):
    """A warning from MuJoCo's C library, e.g. a deprecated attribute in one of Gymnasium's model files."""


@contextlib.contextmanager
def mujoco_warnings(stacklevel: int = 3):
    """Raises the warnings MuJoCo issues inside the block as Python warnings (:class:`MujocoWarning`)
    when the block ends.

    MuJoCo's own handler prints every warning and appends it to ``MUJOCO_LOG.TXT`` in the working
    directory, each time: MuJoCo 4.0 warns that Gymnasium's ``HalfCheetah-v5`` model uses the deprecated
    ``settotalmass`` every time one is made (about a hundred times in one run's evaluations). As
    Python warnings they are shown once per place by the default filter, can be filtered, and turn
    into errors under ``-W error``. They are collected while MuJoCo runs and raised after the block
    ends without an exception (a block that raises propagates its own exception, unmasked): a Python
    exception raised inside MuJoCo's C callback would abort the process. MuJoCo's previous handler is
    restored either way, nested blocks included; the same message is raised once per block. The
    handler is process-wide: use it from one thread at a time.

    Args:
        stacklevel: as in :func:`warnings.warn`, counted from the ``with`` statement's frame (3): a
            function that makes something inside the block passes 4 to point at its caller.

    Example:
        >>> import mujoco
        >>> with warnings.catch_warnings(record=True) as caught:
        ...     warnings.simplefilter("always")
        ...     with mujoco_warnings():
        ...         _ = mujoco.MjModel.from_xml_string(
        ...             '<mujoco><compiler settotalmass="1"/><worldbody><body><freejoint/>'
        ...             '<geom size="1"/></body></worldbody></mujoco>')
        >>> [w.category.__name__ for w in caught], "settotalmass" in str(caught[0].message)
        (['MujocoWarning'], True)
    """
    import mujoco

    raised: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(raised.append)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)
    for message in dict.fromkeys(raised):
        warnings.warn(message, MujocoWarning, stacklevel=stacklevel)


def gym_make(env: str, **kwargs):
    """``gymnasium.make`` of a short env name (``hopper`` -> ``Hopper-v5``); the warnings MuJoCo issues
    while making it are raised as :class:`MujocoWarning` pointing at the caller (:func:`mujoco_warnings`;
    those it issues while stepping, e.g. an unstable simulation, keep MuJoCo's handler). ``kwargs`` go
    to ``gymnasium.make``."""
    import gymnasium as gym

    with mujoco_warnings(stacklevel=4):
        return gym.make(gym_id(env), **kwargs)


def action_bounds(env: str) -> tuple[list[float], list[float]]:
    """``(low, high)`` of the env's action space."""
    made = gym_make(env)
    space = made.action_space
    made.close()
    return space.low.tolist(), space.high.tolist()


def normalized_score(env: str, ret, ref: tuple[float, float] | None = None):
    """D4RL normalised score ``100 (ret - min) / (max - min)``.

    Args:
        env: short env name (selects D4RL's reference returns).
        ret: a return or an array/tensor of returns.
        ref: ``(ref_min, ref_max)`` to use instead of D4RL's (e.g. a Minari dataset's).
    """
    lo, hi = ref if ref is not None else D4RL_REF_SCORES[check_env(env)]
    return 100.0 * (ret - lo) / (hi - lo)
