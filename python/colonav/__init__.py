"""colonav from Python: the colon-navigation simulator of the ``colonav``
Rust workspace as gymnasium environments.

    import colonav, gymnasium

    env = colonav.make("c1", config="configs/quickstart.toml", render_mode="rgb_array")
    env = gymnasium.make("colonav/C1-v0")                      # the same, registered
    envs = colonav.make_vec("c0", num_envs=16)                 # stepped in Rust, GIL released
    envs = gymnasium.make_vec("colonav/C0-v0", num_envs=16)    # the same
    import colonav.sb3; venv = colonav.sb3.VecEnv("c0", num_envs=16)  # for Stable-Baselines3

Registered ids: ``colonav/C0-v0``, ``colonav/C1-v0``, ``colonav/C2-v0`` (a
built-in colon) and ``colonav/Colon-v0`` (the colon of ``config``: a
procedural model or an imported mesh). Errors are :class:`ColonavError`\\ s
whose message is the line the ``colonav`` CLI prints for the same mistake.
"""

from __future__ import annotations

from typing import Any

import gymnasium

from . import _colonav
from ._colonav import derive_seed
from ._common import EPISODE, OBS_KINDS, RENDER_MODES, STEP_F32, STEP_I32, TERMINATIONS
from .env import ColonavEnv
from .errors import ActionError, ColonavError, ConfigError, ResetNeeded, SimulationError
from .vector import ColonavVectorEnv

__all__ = [
    "ActionError",
    "ColonavEnv",
    "ColonavError",
    "ColonavVectorEnv",
    "ConfigError",
    "EPISODE",
    "OBS_KINDS",
    "RENDER_MODES",
    "ResetNeeded",
    "STEP_F32",
    "STEP_I32",
    "SimulationError",
    "TERMINATIONS",
    "derive_seed",
    "make",
    "make_vec",
]


def make(model: str | None = None, **kwargs: Any) -> ColonavEnv:
    """One env: ``make("c1", config="configs/x.toml", render_mode="rgb_array")``.

    See :class:`ColonavEnv` for the arguments.
    """
    return ColonavEnv(model, **kwargs)


def make_vec(model: str | None = None, num_envs: int = 16, **kwargs: Any) -> ColonavVectorEnv:
    """``num_envs`` envs stepped together in Rust: ``make_vec("c0", num_envs=16)``.

    See :class:`ColonavVectorEnv` for the arguments.
    """
    return ColonavVectorEnv(model, num_envs=num_envs, **kwargs)


def _register() -> None:
    for name, model in (("C0", "c0"), ("C1", "c1"), ("C2", "c2"), ("Colon", None)):
        env_id = f"colonav/{name}-v0"
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="colonav.env:ColonavEnv",
            vector_entry_point="colonav.vector:ColonavVectorEnv",
            kwargs={"model": model},
        )


_register()


def __getattr__(name: str):
    # `colonav.sb3` needs stable-baselines3 (and torch): imported on first use only.
    if name == "sb3":
        import importlib

        return importlib.import_module(".sb3", __name__)
    raise AttributeError(f"module 'colonav' has no attribute {name!r}")
