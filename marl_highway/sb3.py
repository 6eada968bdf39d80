"""Stable-Baselines3's ``VecEnv`` over the highways of ``vector_env`` (needs the ``rl``
extra: importing this module imports SB3)."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv


class HighwayVecEnv(VecEnv):
    """``vector_env(..., base_class="stable_baselines3")``: SB3's whole ``VecEnv`` interface
    over a SuperSuit gymnasium vector env of highways (``stacked``).

    ``reset`` returns observations (infos in ``reset_infos``), ``step_wait`` gives ``dones``
    with ``terminal_observation`` and ``TimeLimit.truncated`` in the infos, ``seed(s)`` seeds
    highway ``h`` with ``s + h`` at the next reset, and ``get_attr`` / ``set_attr`` /
    ``env_method`` / ``env_is_wrapped`` reach the highway (``FixedRosterEnv``) behind each
    entry. SuperSuit's own SB3 wrapper (3.11.0) lacks ``seed`` and ``get_attr``, so
    ``PPO(..., seed=S)`` cannot use it. The highways must live in this process
    (``num_cpus=0``)."""

    def __init__(self, stacked: Any) -> None:
        self.highways = [vec.par_env for vec in getattr(stacked, "vec_envs", [])]
        if not self.highways:
            raise ValueError(
                "vector_env: base_class='stable_baselines3' needs num_cpus=0 (the highways "
                "must live in this process for get_attr and env_method); got worker processes"
            )
        self.per_highway = stacked.num_envs // len(self.highways)
        self.stacked = stacked
        self.render_mode = self.highways[0].render_mode
        super().__init__(stacked.num_envs, stacked.observation_space, stacked.action_space)
        self._actions = None

    def _highways(self, indices) -> list[Any]:
        return [self.highways[i // self.per_highway] for i in self._get_indices(indices)]

    def reset(self):
        seed = self._seeds[0] if self._seeds else None
        observations, infos = self.stacked.reset(seed=None if seed is None else int(seed))
        self._reset_seeds()
        self.reset_infos = list(infos)
        return observations

    def seed(self, seed: int | None = None):
        self._seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        return [None if seed is None else seed + h for h in range(len(self.highways))]

    def step_async(self, actions) -> None:
        self._actions = actions

    def step_wait(self):
        observations, rewards, terminations, truncations, infos = self.stacked.step(self._actions)
        dones = np.logical_or(terminations, truncations)
        infos = [dict(info) for info in infos]
        for index in np.flatnonzero(dones):
            infos[index]["TimeLimit.truncated"] = bool(
                truncations[index] and not terminations[index]
            )
        return observations, np.asarray(rewards, dtype=np.float32), dones, infos

    def close(self) -> None:
        self.stacked.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(highway, attr_name) for highway in self._highways(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for highway in self._highways(indices):
            setattr(highway, attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        return [
            getattr(highway, method_name)(*args, **kwargs) for highway in self._highways(indices)
        ]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [isinstance(highway, wrapper_class) for highway in self._highways(indices)]

    def get_images(self):
        return [highway.render() for highway in self.highways]
