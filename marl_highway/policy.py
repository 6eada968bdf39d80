"""The policy protocol: what the episode runner calls, so that it lives beside the runner.

``policies`` implements it (cooperative IDM, the truck's MPC) and re-exports it.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    """Maps one agent's observation to its action.

    ``observation`` is the agent's ``(K + 1, F)`` float32 array (see
    ``marl_highway.HighwayEnv``); the action is ``(2,)`` float ``[delta (rad), a (m/s^2)]``.
    Policies must be picklable so that episodes can run in worker processes.
    """

    def reset(self, seed: int | None = None) -> None:
        """Forget the previous episode; reseed any randomness."""
        ...

    def act(self, observation: np.ndarray) -> np.ndarray:
        """The action ``(2,)`` for one observation."""
        ...


@runtime_checkable
class BatchPolicy(Policy, Protocol):
    """A policy that can also act for many agents at once (one call per step for all the
    agents it drives)."""

    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        """Actions ``(B, 2)`` for observations ``(B, K + 1, F)``."""
        ...


@runtime_checkable
class ReportingPolicy(Policy, Protocol):
    """A policy that reports what it did on its last ``act``: ``diagnostics`` is any value
    (``policies.StepDiagnostics`` for the MPC truck), None before the first step. The runner
    records it per step in ``EpisodeResult.diagnostics``."""

    diagnostics: Any
