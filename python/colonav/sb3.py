"""Stable-Baselines3 ``VecEnv`` over colonav's Rust batch, so SB3's
algorithms train on it directly::

    import colonav.sb3
    from stable_baselines3 import PPO

    env = colonav.sb3.VecEnv("c0", num_envs=16)
    PPO("MlpPolicy", env, seed=1).learn(200_000)

SB3's conventions: ``reset()`` returns the observations only, ``step``
returns ``(obs, rewards, dones, infos)`` with ``dones = terminated |
truncated``; an env whose episode ended was reset within the step, its last
observation is ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]`` tells a horizon cut from a terminal
state. Ended envs also carry ``infos[i]["episode"]`` (``r``, ``l``, ``t`` as
SB3's ``Monitor`` writes them, so SB3 logs ``ep_rew_mean``, plus the
paper's metrics) and ``infos[i]["is_success"]`` (reached the end). Other
envs' infos are empty dicts; the per-step reward terms are in
:class:`colonav.ColonavVectorEnv`'s infos.

Seeds: ``seed(s)`` (SB3 calls it with the algorithm's seed) gives env ``i``
the task seed ``derive_seed(s, "env", i)`` at the next ``reset()``, the envs
of ``colonav train --seed s``.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv as _SB3VecEnv

from . import _colonav
from ._common import (
    EPISODE,
    check_render_mode,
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


class VecEnv(_SB3VecEnv):
    """An SB3 ``VecEnv`` of ``num_envs`` colonav envs stepped in Rust (see the module docs).

    Arguments as :class:`colonav.ColonavVectorEnv`.
    """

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
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ConfigError(f"num_envs = {num_envs!r}: expected an int ≥ 1")
        check_render_mode(render_mode)
        self._obs_kind = parse_obs(obs)
        self._render_mode = render_mode
        n = int(num_envs)
        toml = resolve_config(model, config, overrides)
        self.threads = default_threads(n, threads)
        self._batch = _colonav.Batch(toml, n, needs_frames(self._obs_kind, render_mode), self.threads)
        self._single_obs_space = single_space(self._batch, self._obs_kind)
        self._single_action_space = single_action_space()
        self._actions: np.ndarray | None = None
        self._task_seeds: list[int | None] = [None] * n
        self._t0 = time.time()
        super().__init__(n, self._single_obs_space, self._single_action_space)

    @property
    def config_toml(self) -> str:
        """The resolved config the envs run (TOML)."""
        return self._batch.config_toml

    # ---- seeding and reset -------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        s = check_seed(seed)
        self._task_seeds = [_colonav.derive_seed(s, "env", i) for i in range(self.num_envs)]
        return list(self._task_seeds)

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        opts = options if isinstance(options, list) else [options]
        if any(o for o in opts):
            raise ConfigError("colonav's reset takes no options (use the config)")

    def reset(self):
        self._batch.reset(self._task_seeds)
        self._task_seeds = [None] * self.num_envs
        self.reset_infos = [{} for _ in range(self.num_envs)]
        b = self._batch
        return _copy(select_obs(self._obs_kind, b.obs, b.rgb, b.depth))

    # ---- stepping ------------------------------------------------------------
    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        b = self._batch
        ended = b.step(self._actions)
        self._actions = None
        obs = _copy(select_obs(self._obs_kind, b.obs, b.rgb, b.depth))
        rewards = b.reward.astype(np.float32)
        terminated, truncated = b.terminated, b.truncated
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if ended:
            final = select_obs(self._obs_kind, b.final_obs, b.final_rgb, b.final_depth)
            t = round(time.time() - self._t0, 6)
            for i in np.flatnonzero(dones):
                e = b.episode[i]
                ep = {name: float(e[j]) for j, name in enumerate(EPISODE)}
                ep["length"], ep["success"] = int(ep["length"]), bool(ep["success"])
                ep.update(r=ep["return"], l=ep["length"], t=t)
                infos[i] = {
                    "terminal_observation": {k: v[i].copy() for k, v in final.items()} if isinstance(final, dict) else final[i].copy(),
                    "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                    "episode": ep,
                    "is_success": ep["success"],
                }
        return obs, rewards, dones, infos

    # ---- the rest of SB3's VecEnv interface ------------------------------------
    def close(self) -> None:
        pass

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self._render_mode != "rgb_array":
            return [None] * self.num_envs
        return list(self._batch.rgb.copy())

    def _env_attrs(self) -> dict[str, Any]:
        return {
            "render_mode": self._render_mode,
            "observation_space": self._single_obs_space,
            "action_space": self._single_action_space,
            "config_toml": self._batch.config_toml,
            "spec": None,
            "metadata": {"render_modes": ["rgb_array", "depth_array"], "render_fps": 10},
        }

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        attrs = self._env_attrs()
        if attr_name not in attrs:
            raise AttributeError(f"colonav envs have no attribute {attr_name!r} (they have {', '.join(attrs)})")
        return [attrs[attr_name] for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"colonav envs live in Rust: {attr_name!r} cannot be set per env (change the config)")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise AttributeError(f"colonav envs live in Rust: no per-env method {method_name!r}")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def _copy(x):
    return {k: v.copy() for k, v in x.items()} if isinstance(x, dict) else x.copy()
