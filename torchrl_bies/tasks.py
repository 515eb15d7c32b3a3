"""The tasks the project knows: environments, their dims and action bounds, dataset levels, D4RL
reference returns. A ground-floor module: it imports nothing of the package, and data, behaviour
policies, models, envs and evaluation all read it.

Example:
    >>> gym_id("hopper")
    'Hopper-v5'
    >>> round(normalized_score("hopper", 3234.3), 1)
    100.0
"""
from __future__ import annotations

__all__ = [
    "ENVS",
    "LEVELS",
    "COMPOSITE_LEVELS",
    "D4RL_REF_SCORES",
    "gym_id",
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


def action_bounds(env: str) -> tuple[list[float], list[float]]:
    """``(low, high)`` of the env's action space."""
    import gymnasium as gym

    space = gym.spec(gym_id(env)).make().action_space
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
