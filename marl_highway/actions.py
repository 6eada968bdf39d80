"""The env's actions: one agent's action checked, and a step's actions as the world's
array, with the agents that gave none handled as ``missing_actions`` says."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np


def checked_action(agent: str, action: Any, live: Sequence[str]) -> np.ndarray:
    """``action`` of the live ``agent`` as ``(2,)`` float64 ``[delta, a]``; ``ValueError``
    naming the agent and the value for a finished agent, non-numbers, a wrong shape, NaN or
    infinity."""
    if agent not in live:
        raise ValueError(f"agent {agent!r} is done and cannot act (action {action!r})")
    try:
        value = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(
            f"action of agent {agent!r} must be numbers [delta (rad), a (m/s^2)], got {action!r}"
        ) from error
    if value.shape != (2,):
        raise ValueError(
            f"action of agent {agent!r} must have shape (2,) [delta, a], got shape "
            f"{value.shape}: {action!r}"
        )
    if not np.all(np.isfinite(value)):
        raise ValueError(
            f"action of agent {agent!r} must be finite [delta (rad), a (m/s^2)], got {action!r}"
        )
    return value


def action_array(
    actions: Mapping[str, Any],
    live: Sequence[str],
    slots: Mapping[str, int],
    num_vehicles: int,
    check: Callable[[str, Any], np.ndarray],
    missing: str = "raise",
) -> np.ndarray:
    """``(V, 2)`` float64 actions of a step, every one ``check``-ed first (nothing changes
    on an error); live agents missing from ``actions`` raise (naming them) unless
    ``missing == "zero"``."""
    if not isinstance(actions, dict):
        raise ValueError(f"actions must be a dict from agent id to action, got {actions!r}")
    array = np.zeros((num_vehicles, 2))
    for agent, action in actions.items():
        array[slots[agent]] = check(agent, action)
    absent = [agent for agent in live if agent not in actions]
    if absent and missing == "raise":
        shown = ", ".join(repr(a) for a in absent[:5]) + (" ..." if len(absent) > 5 else "")
        raise ValueError(
            f"actions is missing {len(absent)} live agent(s): {shown}; give every agent in "
            "env.agents an action (or make the env with missing_actions='zero' to drive "
            "the missing ones with zero steering and acceleration)"
        )
    return array
