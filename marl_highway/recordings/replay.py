"""Replaying a recording around a vehicle that deviates from its log: the reactive takeover.

Every replayed vehicle is put on its logged state at each step (log replay, as SMARTS and
MetaDrive replay recorded traffic). A vehicle that deviates from its log (the planning truck,
or a vehicle already handed over) can make a replayed vehicle's log unsafe: the replayed
vehicle would then drive into, or closer than it safely would to, something that was not
there when it was recorded. Such a vehicle hands over to a reactive driver (cooperative IDM
with a driver fitted from its track, ``marl_highway.recordings.fit_drivers``) for the rest of
the replay; it never hands back.

The rule (``TakeoverRule``), for a replayed vehicle ``i`` at its logged state of the next step
and each deviating vehicle ``j`` at its actual state: the gap ``g`` from ``i``'s front to
``j``'s rear, where ``j`` overlaps ``i`` laterally (within ``lateral_margin``) and is not
entirely behind it (``inf`` otherwise). ``i`` hands over when::

    g_actual < min_gap + time_gap * v_i + max(v_i - v_j, 0)^2 / (2 brake)
    and    g_actual < g_logged - tolerance

with ``v_j`` the deviating vehicle's actual speed (the last term is the distance ``i`` needs
to shed the speed it has over ``j`` at ``brake``, so that a follower of a vehicle braking
hard hands over while it can still stop) and ``g_logged`` the same gap between the two logs
(``inf`` where ``j`` has no log then): a gap as short as the log's own is what happened,
not a deviation's doing. A vehicle that
only the log's own traffic endangers is never handed over, so a replay whose truck follows
its log hands nothing over. Vectorised over vehicle pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marl_highway.geometry import vehicle_extents
from marl_highway.validation import check_numbers
from marl_highway.world import World


@dataclass(frozen=True)
class TakeoverRule:
    """When a replayed vehicle hands over to its reactive driver (module docstring); SI
    units. Sources: ``docs/parameters.md``."""

    time_gap: float = 1.0
    """s of the replayed vehicle's speed: the shortest gap it keeps to a deviating vehicle
    ahead (about the 1.1 s mean of close following, ``../shared/scenario-facts.md`` sec. 2)."""
    min_gap: float = 2.0
    """m: the gap at standstill (the IDM's jam distance of the recorded drivers)."""
    lateral_margin: float = 0.3
    """m: boxes this close laterally share a lane for the rule."""
    tolerance: float = 0.5
    """m by which the actual gap must fall short of the logged one."""
    brake: float = 3.0
    """m/s^2 at which the replayed vehicle is assumed to shed its speed over the deviating
    one (below the cars' 4 m/s^2 limit, so that the reactive driver has room to spare)."""

    def __post_init__(self) -> None:
        check_numbers(self, ("time_gap", "min_gap", "lateral_margin", "tolerance"), positive=False)
        check_numbers(self, ("brake",))


def gaps_ahead(world: World, behind_state: np.ndarray, ahead_state: np.ndarray,
               margin: float) -> np.ndarray:  # fmt: skip
    """``(V, V)`` m: entry ``[i, j]`` the gap from vehicle ``i``'s front at ``behind_state``
    to vehicle ``j``'s rear at ``ahead_state`` (both ``(V, 5)``, the world's geometry),
    where their boxes come within ``margin`` m laterally and ``j`` is not entirely behind
    ``i``; ``inf`` elsewhere and on the diagonal."""
    x_min_i, x_max_i, y_min_i, y_max_i = vehicle_extents(world.footprint(behind_state))
    x_min_j, x_max_j, y_min_j, y_max_j = vehicle_extents(world.footprint(ahead_state))
    lateral = (y_min_j[None, :] < y_max_i[:, None] + margin) & (
        y_max_j[None, :] > y_min_i[:, None] - margin
    )
    not_behind = x_max_j[None, :] > x_min_i[:, None]
    gap = x_min_j[None, :] - x_max_i[:, None]
    gap = np.where(lateral & not_behind, gap, np.inf)
    np.fill_diagonal(gap, np.inf)
    return gap


def takeovers(
    world: World,
    logged: np.ndarray,
    logged_present: np.ndarray,
    replaying: np.ndarray,
    rule: TakeoverRule,
) -> np.ndarray:
    """``(V,)`` bool: the replayed vehicles (``replaying``, present in the log) whose logged
    state ``logged (V, 5)`` of the next step the deviating vehicles of ``world`` (alive, not
    replaying) make unsafe (module docstring). ``logged_present (V,)`` says who has a log
    then; ``world`` holds the actual states."""
    deviating = world.alive & ~replaying
    candidates = replaying & logged_present
    if not (deviating.any() and candidates.any()):
        return np.zeros(world.num_vehicles, dtype=bool)
    logged_safe = np.where(logged_present[:, None], logged, world.state)
    actual = gaps_ahead(world, logged_safe, world.state, rule.lateral_margin)
    recorded = gaps_ahead(world, logged_safe, logged_safe, rule.lateral_margin)
    recorded[:, ~logged_present] = np.inf
    speed = np.maximum(logged_safe[:, 2], 0.0)
    closing = np.maximum(speed[:, None] - world.state[None, :, 2], 0.0)
    safe = rule.min_gap + rule.time_gap * speed[:, None] + closing**2 / (2.0 * rule.brake)
    unsafe = (actual < safe) & (actual < recorded - rule.tolerance)
    unsafe &= deviating[None, :]
    return candidates & unsafe.any(axis=1)
