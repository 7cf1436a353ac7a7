"""Many navigation envs stepped together in Rust, as a ``gymnasium.vector.VectorEnv``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from . import _colonav
from ._common import (
    BOOL_COLUMNS,
    EPISODE,
    RENDER_FPS,
    RENDER_MODES,
    STEP_F32,
    STEP_I32,
    check_render_mode,
    check_reset_options,
    check_seed,
    default_threads,
    needs_frames,
    parse_obs,
    resolve_config,
    select_obs,
    single_action_space,
    single_space,
)
from .errors import ConfigError


class ColonavVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` navigation envs in one Rust batch (``colonav::task``).

    One ``step`` hands the actions to Rust, releases the GIL and steps every
    env there — spread over ``threads`` worker threads with ground-truth
    depth, one DepthColNet pass for all frames with ``nav.depth_source =
    "model"`` — writing observations, rewards, flags and infos into numpy
    arrays the env owns; no per-env Python object is made.

    Autoreset: ``AutoresetMode.SAME_STEP`` (``metadata["autoreset_mode"]``):
    an env whose episode ends is reset within the same ``step``; the returned
    observation is the new start's, the last one is in
    ``infos["final_obs"][i]`` (``infos["_final_obs"]`` marks the envs), and
    the episode's return, length and paper metrics are in
    ``infos["episode"]`` (masked by ``infos["_episode"]``; also under
    ``infos["final_info"]``). Per-step infos (``r_dis`` … ``r_rate``,
    ``progress``, ``s_mm``, ``target_px``, ``tip_contact``,
    ``body_contacts``, ``target_lost``, ``centred``, ``termination``) are
    arrays over all envs.

    Seeds: ``reset(seed=s)`` gives env ``i`` the task seed ``derive_seed(s,
    "env", i)`` — the envs of ``colonav train --seed s`` — and ``reset(seed=[s_0,
    …])`` gives env ``i`` the stream of a single env reset with ``s_i``.

    Args are those of :class:`colonav.ColonavEnv`, plus ``num_envs``,
    ``threads`` (default: ``RAYON_NUM_THREADS``, else the CPU count, at most
    one per env) and ``copy`` (True: return new arrays every step, as
    gymnasium's vector envs do; False: the env's own arrays, overwritten by
    the next step).
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": RENDER_MODES, "render_fps": RENDER_FPS}

    def __init__(
        self,
        model: str | None = None,
        *,
        num_envs: int = 16,
        config: Any = None,
        overrides: Mapping | None = None,
        obs: str | Sequence[str] = "vector",
        render_mode: str | None = None,
        threads: int | None = None,
        copy: bool = True,
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ConfigError(f"num_envs = {num_envs!r}: expected an int ≥ 1")
        check_render_mode(render_mode)
        self._obs_kind = parse_obs(obs)
        self.render_mode = render_mode
        self.num_envs = int(num_envs)
        self.copy = copy
        toml = resolve_config(model, config, overrides)
        self.threads = default_threads(self.num_envs, threads)
        self._batch = _colonav.Batch(toml, self.num_envs, needs_frames(self._obs_kind, render_mode), self.threads)
        self.single_observation_space = single_space(self._batch, self._obs_kind)
        self.single_action_space = single_action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._seeded = False

    @property
    def config_toml(self) -> str:
        """The resolved config the envs run (TOML)."""
        return self._batch.config_toml

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None):
        check_reset_options(options)
        task_seeds = self._task_seeds(seed)
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) else None)
        self._batch.reset(task_seeds)
        self._seeded = True
        b = self._batch
        return self._get(select_obs(self._obs_kind, b.obs, b.rgb, b.depth)), {}

    def _task_seeds(self, seed) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            if self._seeded:
                return [None] * n
            master = int(self.np_random.integers(2**63))  # unseeded first reset: random streams
            return [_colonav.derive_seed(master, "env", i) for i in range(n)]
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            s = check_seed(seed)
            return [_colonav.derive_seed(s, "env", i) for i in range(n)]
        seeds = list(seed)
        if len(seeds) != n:
            raise ConfigError(f"reset: {len(seeds)} seeds for {n} envs")
        return [None if s is None else _colonav.derive_seed(check_seed(s, f"seed[{i}]"), "env", 0) for i, s in enumerate(seeds)]

    def step(self, actions):
        b = self._batch
        ended = b.step(np.asarray(actions, dtype=np.float32))
        obs = self._get(select_obs(self._obs_kind, b.obs, b.rgb, b.depth))
        infos = self._step_infos()
        if ended:
            done = b.terminated | b.truncated
            final = select_obs(self._obs_kind, b.final_obs, b.final_rgb, b.final_depth)
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = {k: v[i].copy() for k, v in final.items()} if isinstance(final, dict) else final[i].copy()
            episode = {name: b.episode[:, j].copy() for j, name in enumerate(EPISODE)}
            episode["length"] = np.nan_to_num(episode["length"]).astype(np.int64)  # NaN in rows without an end
            episode["success"] = episode["success"] > 0.5
            episode["r"], episode["l"] = episode["return"], episode["length"]
            infos["final_obs"], infos["_final_obs"] = final_obs, done
            infos["episode"], infos["_episode"] = episode, done.copy()
            infos["final_info"] = {"episode": episode, "_episode": done.copy()}
            infos["_final_info"] = done.copy()
        return obs, self._get(b.reward), self._get(b.terminated), self._get(b.truncated), infos

    def render(self):
        """The current frames of all envs: ``[n, H, W, 3]`` uint8 or ``[n, H, W]`` depth (mm)."""
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: pass render_mode='rgb_array' or 'depth_array'")
            return None
        b = self._batch
        return b.rgb.copy() if self.render_mode == "rgb_array" else b.depth[..., 0].copy()

    def close_extras(self, **kwargs):
        pass

    def _get(self, x):
        if isinstance(x, dict):
            return {k: self._get(v) for k, v in x.items()}
        return x.copy() if self.copy else x

    def _step_infos(self) -> dict[str, Any]:
        b = self._batch
        n = self.num_envs
        f, k = b.step_f32, b.step_i32
        infos: dict[str, Any] = {}
        for j, name in enumerate(STEP_F32):
            if not name.startswith("target_"):
                infos[name] = f[:, j].copy()
        ix, iy = STEP_F32.index("target_x"), STEP_F32.index("target_y")
        infos["target_px"] = f[:, [ix, iy]]
        for j, name in enumerate(STEP_I32):
            col = k[:, j]
            infos[name] = col != 0 if name in BOOL_COLUMNS else col.copy()
        for name in list(infos):
            infos["_" + name] = np.ones(n, dtype=np.bool_)
        return infos
