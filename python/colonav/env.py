"""The single navigation env as a ``gymnasium.Env``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from . import _colonav
from ._common import (
    BOOL_COLUMNS,
    EPISODE,
    RENDER_FPS,
    RENDER_MODES,
    STEP_F32,
    STEP_I32,
    TERMINATIONS,
    check_render_mode,
    check_reset_options,
    check_seed,
    needs_frames,
    parse_obs,
    resolve_config,
    select_obs,
    single_action_space,
    single_space,
)
from .errors import ResetNeeded


class ColonavEnv(gym.Env):
    """The paper's navigation MDP over one colon (``colonav::task::NavTask``).

    Args:
        model: ``"c0"``, ``"c1"``, ``"c2"`` (a built-in colon), a mesh file
            (``.obj``, ``.stl``, ``.ply``, in mm), or None for the config's colon.
        config: an experiment config (TOML file) or a dict of overrides of the defaults.
        overrides: a nested dict applied on top (``{"camera": {"width": 32}}``).
        obs: ``"vector"`` (the paper's 4-D observation, default), ``"rgb"``
            (uint8 H×W×3), ``"depth"`` (float32 mm H×W×1, the renderer's
            ground truth) or a list of them (a Dict observation).
        render_mode: None, ``"rgb_array"`` or ``"depth_array"``.

    Observation space: see :func:`colonav._common.single_space`; action
    space: ``Box([-1, 1]³)`` (pitch, yaw, axial), values outside clipped.
    ``reset(seed=s)`` is deterministic per seed (task seed ``derive_seed(s,
    "env", 0)``, the first env of ``colonav train --seed s``); ``reset()``
    continues the env's stream of starts. ``terminated``: the end was
    reached or there were too many collision steps; ``truncated``: the
    horizon (``reward.horizon_steps``). ``info``: the reward terms
    (``r_dis`` … ``r_rate``), contacts, progress (s / L_c), the perceived
    target (pixels) and, at the episode's end, ``episode``: its return,
    length and the paper's metrics (``d_geo``, ``s_nav``, ``jerk_mm_s3``, …).
    """

    metadata = {"render_modes": RENDER_MODES, "render_fps": RENDER_FPS}

    def __init__(
        self,
        model: str | None = None,
        *,
        config: Any = None,
        overrides: Mapping | None = None,
        obs: str | Sequence[str] = "vector",
        render_mode: str | None = None,
    ):
        check_render_mode(render_mode)
        self._obs_kind = parse_obs(obs)
        self.render_mode = render_mode
        toml = resolve_config(model, config, overrides)
        self._batch = _colonav.Batch(toml, 1, needs_frames(self._obs_kind, render_mode), 1)
        self.observation_space = single_space(self._batch, self._obs_kind)
        self.action_space = single_action_space()
        self._seeded = False
        self._over = False

    @property
    def config_toml(self) -> str:
        """The resolved config the env runs (TOML): write it to a file for ``colonav train``."""
        return self._batch.config_toml

    @property
    def colon_length_mm(self) -> float:
        """The colon's centerline length L_c, mm."""
        return self._batch.colon_length_mm

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Starts an episode; ``seed`` as the class docs say. ``options={"task_seed": k}``
        sets the task seed itself, e.g. ``derive_seed(s, "eval", i)``: episode ``i``
        of ``colonav eval --seed s``."""
        if seed is not None:
            seed = check_seed(seed)
        options = dict(options or {})
        forced = options.pop("task_seed", None)
        check_reset_options(options)
        super().reset(seed=seed)
        if forced is not None:
            task_seed = check_seed(forced, "task_seed")
        elif seed is not None:
            task_seed = _colonav.derive_seed(seed, "env", 0)
        elif not self._seeded:
            # Unseeded first reset: a random stream (gymnasium's convention).
            task_seed = _colonav.derive_seed(int(self.np_random.integers(2**63)), "env", 0)
        else:
            task_seed = None
        self._seeded = True
        self._batch.reset([task_seed])
        self._over = False
        return self._observation(final=False), {}

    def step(self, action):
        if self._over:
            raise ResetNeeded("step() after the episode ended (terminated or truncated): call reset() first")
        b = self._batch
        ended = b.step(np.asarray(action, dtype=np.float32))
        terminated = bool(b.terminated[0])
        truncated = bool(b.truncated[0])
        self._over = ended > 0
        obs = self._observation(final=self._over)
        return obs, float(b.reward[0]), terminated, truncated, self._info()

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: pass render_mode='rgb_array' or 'depth_array' to the env")
            return None
        b = self._batch
        if self.render_mode == "rgb_array":
            return (b.final_rgb if self._over else b.rgb)[0].copy()
        return (b.final_depth if self._over else b.depth)[0, :, :, 0].copy()

    def close(self):
        pass

    def _observation(self, final: bool):
        b = self._batch
        if final:
            vector, rgb, depth = b.final_obs, b.final_rgb, b.final_depth
        else:
            vector, rgb, depth = b.obs, b.rgb, b.depth
        pick = lambda a: None if a is None else a[0].copy()  # noqa: E731
        return select_obs(self._obs_kind, pick(vector), pick(rgb), pick(depth))

    def _info(self) -> dict[str, Any]:
        b = self._batch
        f, k = b.step_f32[0], b.step_i32[0]
        info: dict[str, Any] = {name: float(f[j]) for j, name in enumerate(STEP_F32) if not name.startswith("target_")}
        info["target_px"] = np.array([f[STEP_F32.index("target_x")], f[STEP_F32.index("target_y")]], dtype=np.float32)
        for j, name in enumerate(STEP_I32):
            if name == "termination":
                info[name] = TERMINATIONS[k[j]]
            elif name in BOOL_COLUMNS:
                info[name] = bool(k[j])
            else:
                info[name] = int(k[j])
        if self._over:
            e = b.episode[0]
            ep = {name: float(e[j]) for j, name in enumerate(EPISODE)}
            ep["length"] = int(ep["length"])
            ep["success"] = bool(ep["success"])
            ep["r"], ep["l"] = ep["return"], ep["length"]
            info["episode"] = ep
            info["is_success"] = ep["success"]
        return info
