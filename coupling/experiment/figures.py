"""Figures of the paper: the loss distribution (Fig. 4), DMPC iterates (Fig. 2), a GIF.

Needs matplotlib (``pip install 'marl-highway[viz]'``). Figures are ``matplotlib.figure.Figure``
objects drawn off screen, so the process's pyplot state and backend are left alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import marl_highway
from coupling.experiment.episodes import SweepTask, TableIEpisode
from marl_highway.runner import act_all, reset_policies


def _figure(**options: Any):
    try:
        from matplotlib.figure import Figure
    except ImportError as error:
        raise ValueError("figures need matplotlib: pip install 'marl-highway[viz]'") from error
    return Figure(**options)


def _save(figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    return path


def loss_figure(rows: Sequence[dict], path: str | Path) -> Path:
    """Histograms of ``L`` (bottom) and ``L^{p+1} - L^p`` (top) over every PP-DMPC iterate,
    one colour per sigma (paper Fig. 4).

    The changes shown are those between accepted iterates, which Algorithm 1 makes negative;
    a run stops at the first rise, so the positive changes are exactly the rejected final
    iterates, counted in the legend.
    """
    by_sigma: dict[float, dict[str, list]] = {}
    for row in rows:
        if row.get("controller") != "pp-dmpc":
            continue
        group = by_sigma.setdefault(float(row["sigma"]), {"losses": [], "loss_changes": []})
        group["losses"] += row.get("losses") or []
        group["loss_changes"] += row.get("loss_changes") or []
    figure = _figure(figsize=(6.4, 5.6))
    top, bottom = figure.subplots(2, 1)
    for sigma, group in sorted(by_sigma.items()):
        losses = np.asarray(group["losses"])
        changes = np.asarray(group["loss_changes"])
        accepted = changes[changes <= 0]
        if losses.size:
            bottom.hist(losses, bins=60, alpha=0.5, label=f"sigma_a = {sigma:g}", density=True)
        if accepted.size:
            label = f"sigma_a = {sigma:g} ({changes.size - accepted.size} rises rejected)"
            top.hist(accepted, bins=60, alpha=0.5, label=label, density=True)
    top.set_xlabel("L^{p+1} - L^p between accepted iterates")
    bottom.set_xlabel("L")
    for axes in (top, bottom):
        axes.set_ylabel("density")
        axes.legend()
    return _save(figure, path)


def iterates_figure(path: str | Path, episode: TableIEpisode, task: SweepTask) -> Path:
    """The ego plan and an adjacent car's prediction at p = 0, p = 5 and the final iterate of
    Algorithm 1 for the right-lane-change controller, at the step of the sweep's episode
    ``task`` (a PP-DMPC one) with the most iterations, the first such step on a tie (paper
    Fig. 2)."""
    env = episode.make_env()
    policies = episode.policies(env, task)
    truck = policies[marl_highway.TRUCK_AGENT]
    truck.keep_iterates = True
    reset_policies(env, policies, task.seed)  # as in the sweep's episode of this task
    verification = episode.verification(env, task.seed)
    options = None if verification is None else {"scenario_attempt": verification.attempt}
    observations, _ = env.reset(seed=task.seed, options=options)
    best = None
    while env.agents:
        actions = act_all(policies, {agent: observations[agent] for agent in env.agents})
        result = truck.last_results.get("rc")
        if result is not None and (best is None or result.iterations > best.iterations):
            best = result
        observations, *_ = env.step(actions)
    if best is None:
        raise ValueError(f"seed {task.seed}: the truck never planned a right lane change")
    lane_width = env.config.road.lane_width
    first = best.predictions[0]
    truck_x = best.ego_iterates[0].states[0, 0]
    in_target = np.flatnonzero(first.states[0, :, 1] < lane_width)
    if in_target.size == 0:
        in_target = np.arange(first.num_vehicles)
    car = in_target[np.argmin(np.abs(first.states[0, in_target, 0] - truck_x))]
    last = len(best.ego_iterates) - 1
    shown = sorted({0, min(5, last), last})
    figure = _figure(figsize=(6.4, 2.0 * len(shown)))
    axes = np.atleast_1d(figure.subplots(len(shown), 1, sharex=True))
    for axis, p in zip(axes, shown, strict=True):
        ego = best.ego_iterates[p].states
        predicted = best.predictions[p].states[:, car]
        axis.plot(ego[:, 0], ego[:, 1], "o-", color="tab:blue", markersize=2, label="ego plan")
        axis.plot(predicted[:, 0], predicted[:, 1], "o-", color="tab:purple", markersize=2,
                  label=f"car slot {int(first.slots[car])}")  # fmt: skip
        for lane in range(env.config.road.num_lanes + 1):
            axis.axhline(lane * lane_width, color="grey", linewidth=0.6, linestyle="--")
        axis.set_ylabel("p_y (m)")
        axis.set_title(f"p = {p}" + (" (final)" if p == last else ""), fontsize=9)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("p_x (m)")
    return _save(figure, path)


GIF_OVERLAYS = ("plan", "plans", "predictions")
"""What the sweep's GIF draws over the road (``coupling.overlays``)."""


def episode_gif(
    path: str | Path,
    episode: TableIEpisode,
    task: SweepTask,
    overlays: tuple[str, ...] = GIF_OVERLAYS,
) -> Path:
    """A GIF of the sweep's episode ``task`` with the truck's ``overlays``."""
    result, _, env, _ = episode.play(task, record_frames=True, overlays=overlays)
    return marl_highway.save_gif(result.frames, path, fps=env.metadata["render_fps"])
