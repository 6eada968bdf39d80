"""The policy protocol: anything that maps an observation to an action."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    """Maps one agent's observation to its action.

    ``observation`` is the agent's ``(K + 1, F)`` float32 array (see
    ``marl_highway.HighwayEnv``); the action is ``(2,)`` float ``[delta (rad), a (m/s^2)]``.
    Policies may also offer ``act_batch(observations (B, K + 1, F)) -> (B, 2)`` for speed,
    and must be picklable so that episodes can run in worker processes.
    """

    def reset(self, seed: int | None = None) -> None:
        """Forget the previous episode; reseed any randomness."""
        ...

    def act(self, observation: np.ndarray) -> np.ndarray:
        """The action ``(2,)`` for one observation."""
        ...
