"""What the truck planned and predicted, as ``marl_highway.render.Overlay`` lines for frames.

Kinds (``OVERLAY_KINDS``): ``plan``, the chosen controller's planned path of the truck's
joint; ``plans``, the other controllers' plans; ``predictions``, the cars' predicted paths
that the chosen plan was made against; ``iterates``, the chosen controller's Algorithm 1
plan iterates (PP-DMPC only; the policy must keep them, ``keep_iterates``). A frame is drawn
after the step, so every path starts at its plan's second stage, the state the frame shows.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from marl_highway.render import Overlay
from marl_highway.validation import check_choice
from policies import Maneuver

OVERLAY_KINDS = ("plan", "plans", "predictions", "iterates")
PLAN_COLOUR = (0, 230, 255)
OTHER_PLANS_COLOUR = (185, 185, 185)
PREDICTION_COLOUR = (240, 90, 240)
ITERATE_COLOUR = (255, 150, 40)
TRUCK_PLAN_COLOURS = (PLAN_COLOUR, (255, 225, 0), (120, 255, 120), (255, 120, 200))
"""The chosen plan's colour of truck 0, 1, ... when several trucks are drawn."""


def check_overlays(kinds: Sequence[str]) -> tuple[str, ...]:
    """``kinds`` as a tuple, each one of ``OVERLAY_KINDS``."""
    for kind in kinds:
        check_choice("overlays", "kind", kind, OVERLAY_KINDS)
    return tuple(kinds)


def truck_overlays(truck: Any, kinds: Sequence[str]) -> list[Overlay]:
    """The overlays ``kinds`` of the MPC truck policy ``truck`` after its last ``act``
    (none before its first, or for a policy without plans)."""
    diagnostics = getattr(truck, "diagnostics", None)
    plans = getattr(truck, "plans", {})
    if diagnostics is None or not plans:
        return []
    chosen = Maneuver(diagnostics.decision)
    overlays: list[Overlay] = []
    if "iterates" in kinds:
        result = getattr(truck, "last_results", {}).get(chosen.value)
        for iterate in getattr(result, "ego_iterates", [])[:-1]:
            overlays.append(Overlay(iterate.states[1:, :2], ITERATE_COLOUR, 1, "iterates"))
    if "plans" in kinds:
        for maneuver, solution in plans.items():
            if maneuver is not chosen:
                overlays.append(
                    Overlay(solution.states[1:, :2], OTHER_PLANS_COLOUR, 1, "other plans")
                )
    if "predictions" in kinds:
        prediction = getattr(truck, "predictions", {}).get(chosen)
        if prediction is not None:
            for vehicle in range(prediction.states.shape[1]):
                if prediction.valid[1:, vehicle].all():
                    points = prediction.states[1:, vehicle, :2]
                    overlays.append(Overlay(points, PREDICTION_COLOUR, 1, "predicted cars"))
    if "plan" in kinds:
        overlays.append(
            Overlay(plans[chosen].states[1:, :2], PLAN_COLOUR, 2, f"plan ({chosen.value})")
        )
    return overlays


def trucks_overlays(trucks: Sequence[Any], kinds: Sequence[str]) -> list[Overlay]:
    """``truck_overlays`` of every truck policy in ``trucks`` (roster order; None for a truck
    that is no longer on the road). With several, each label names its truck ("truck 1: plan
    (rc)") and each chosen plan has its own colour (``TRUCK_PLAN_COLOURS``)."""
    if len(trucks) == 1:
        return [] if trucks[0] is None else truck_overlays(trucks[0], kinds)
    overlays = []
    for index, truck in enumerate(trucks):
        if truck is None:
            continue
        for overlay in truck_overlays(truck, kinds):
            if overlay.colour == PLAN_COLOUR:
                overlay = overlay._replace(colour=TRUCK_PLAN_COLOURS[index % 4])
            label = None if overlay.label is None else f"truck {index}: {overlay.label}"
            overlays.append(overlay._replace(label=label))
    return overlays
