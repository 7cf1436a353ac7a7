"""What the single env, the vector env and the SB3 adapter share: argument
handling, spaces, seeds and the names of the per-step info columns."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from . import _colonav
from .errors import ConfigError

#: Observation kinds: the paper's 4-D vector, the RGB frame (uint8, H×W×3)
#: and the ground-truth depth (float32 mm, H×W×1).
OBS_KINDS = ("vector", "rgb", "depth")
#: Render modes: the RGB frame (H×W×3 uint8) or the depth (H×W float32 mm).
RENDER_MODES = ["rgb_array", "depth_array"]
#: The control step is 0.1 s by default: 10 frames per second.
RENDER_FPS = 10

STEP_F32 = tuple(_colonav.STEP_F32)
STEP_I32 = tuple(_colonav.STEP_I32)
EPISODE = tuple(_colonav.EPISODE)
TERMINATIONS = tuple(_colonav.TERMINATIONS)
#: int32 step columns that are flags (returned as bool).
BOOL_COLUMNS = ("tip_contact", "target_lost", "centred")
#: Largest task seed (seeds are unsigned 64-bit).
MAX_SEED = 2**64 - 1


def resolve_config(model: str | None, config: Any, overrides: Mapping | None) -> str:
    """The resolved config (TOML) of the ``model``, ``config`` and ``overrides`` arguments.

    ``config`` is a TOML file (str or path-like), a dict of overrides of the
    defaults, or None; ``overrides`` a nested dict applied on top
    (``{"camera": {"width": 32}}``). Raises :class:`ConfigError` with the
    CLI's message.
    """
    path = None
    merged: dict = {}
    if isinstance(config, Mapping):
        _merge(merged, config)
    elif config is not None:
        try:
            path = os.fspath(config)
        except TypeError:
            raise ConfigError(f"config: expected a TOML file path or a dict of overrides, got {type(config).__name__}") from None
    if overrides is not None:
        if not isinstance(overrides, Mapping):
            raise ConfigError(f"overrides: expected a dict, got {type(overrides).__name__}")
        _merge(merged, overrides)
    if model is not None and not isinstance(model, (str, os.PathLike)):
        raise ConfigError(f"model: expected a name (c0, c1, c2) or a mesh file path, got {type(model).__name__}")
    model = os.fspath(model) if model is not None else None
    return _colonav.resolve_config(model, path, merged or None)


def _merge(into: dict, other: Mapping) -> None:
    for k, v in other.items():
        if isinstance(v, Mapping) and isinstance(into.get(k), dict):
            _merge(into[k], v)
        elif isinstance(v, Mapping):
            into[k] = {}
            _merge(into[k], v)
        else:
            into[k] = v


def parse_obs(obs: str | Sequence[str]) -> tuple[str, ...] | str:
    """``"vector"``, ``"rgb"``, ``"depth"``, or a sequence of them (a Dict observation)."""
    if isinstance(obs, str):
        if obs not in OBS_KINDS:
            raise ConfigError(f"obs = {obs!r}: expected one of {', '.join(OBS_KINDS)} or a list of them")
        return obs
    kinds = tuple(obs)
    bad = [k for k in kinds if k not in OBS_KINDS]
    if bad or not kinds or len(set(kinds)) != len(kinds):
        raise ConfigError(f"obs = {list(kinds)!r}: expected distinct names among {', '.join(OBS_KINDS)}")
    return kinds


def needs_frames(obs: tuple[str, ...] | str, render_mode: str | None) -> bool:
    """Whether the envs must keep their frames (image observations or rendering)."""
    kinds = (obs,) if isinstance(obs, str) else obs
    return render_mode is not None or any(k != "vector" for k in kinds)


def check_render_mode(render_mode: str | None) -> None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ConfigError(f"render_mode = {render_mode!r}: expected None or one of {', '.join(RENDER_MODES)}")


def single_space(batch, obs: tuple[str, ...] | str) -> spaces.Space:
    """The observation space of one env.

    The vector ``[x_norm, y_norm, Δx_norm, Δy_norm]``: the target's position
    in [-1, 1]²; ``Δ`` in [-2, 0]² with the paper's literal formula
    (``nav.literal_paper_delta = true``, the default), else in [-1, 1]².
    """
    def one(kind: str) -> spaces.Space:
        if kind == "vector":
            lo_d, hi_d = (-2.0, 0.0) if batch.literal_paper_delta else (-1.0, 1.0)
            low = np.array([-1.0, -1.0, lo_d, lo_d], dtype=np.float32)
            high = np.array([1.0, 1.0, hi_d, hi_d], dtype=np.float32)
            return spaces.Box(low, high, dtype=np.float32)
        if kind == "rgb":
            return spaces.Box(0, 255, (batch.height, batch.width, 3), dtype=np.uint8)
        return spaces.Box(0.0, batch.far_mm, (batch.height, batch.width, 1), dtype=np.float32)

    if isinstance(obs, str):
        return one(obs)
    return spaces.Dict({k: one(k) for k in obs})


ACTION_SPACE_DOC = "Box([-1, 1]³, float32): (pitch, yaw, axial); values outside are clipped."


def single_action_space() -> spaces.Box:
    """(pitch, yaw, axial) in [-1, 1]³, float32."""
    return spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)


def check_seed(seed: Any, what: str = "seed") -> int:
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ConfigError(f"{what} = {seed!r}: expected an int in [0, 2**64)")
    seed = int(seed)
    if not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"{what} = {seed}: expected an int in [0, 2**64)")
    return seed


def default_threads(num_envs: int, threads: int | None) -> int:
    """Worker threads: ``threads``, else ``RAYON_NUM_THREADS``, else the CPU count; at most one per env."""
    if threads is None:
        env = os.environ.get("RAYON_NUM_THREADS", "")
        threads = int(env) if env.isdigit() and int(env) > 0 else (os.cpu_count() or 1)
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ConfigError(f"threads = {threads!r}: expected an int ≥ 1")
    return max(1, min(int(threads), num_envs))


def check_reset_options(options: Mapping | None) -> None:
    if options:
        raise ConfigError(f"reset options {sorted(options)!r}: unknown (a single env takes only 'task_seed'; change the rest in the config)")


def select_obs(obs: tuple[str, ...] | str, vector, rgb, depth):
    """The observation of kind(s) ``obs`` from the three arrays (same leading index)."""
    arrays = {"vector": vector, "rgb": rgb, "depth": depth}
    if isinstance(obs, str):
        return arrays[obs]
    return {k: arrays[k] for k in obs}
