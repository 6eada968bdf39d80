"""Frames worth looking at: markings, the exit, labels, legend, overlays, the README's GIF."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import marl_highway
from marl_highway.render import (
    EXIT,
    MARKING,
    PANEL,
    TRACTOR,
    TRAILER,
    Overlay,
    render_frame,
)

README_GIF = Path(__file__).resolve().parent.parent / "docs" / "results" / "figures" / "episode.gif"


def near(frame: np.ndarray, colour, tolerance: int = 12) -> np.ndarray:
    """``(H, W)`` bool: pixels within ``tolerance`` of ``colour`` in every channel (a GIF's
    palette may shift a colour by a few levels)."""
    return (np.abs(frame.astype(int) - np.array(colour)) <= tolerance).all(axis=2)


def line_groups(mask: np.ndarray) -> int:
    rows = np.flatnonzero(mask.any(axis=1))
    return len(np.split(rows, np.flatnonzero(np.diff(rows) > 1) + 1)) if rows.size else 0


def test_the_exit_is_drawn_in_view_and_pointed_at_out_of_view():
    env = marl_highway.parallel_env(num_cars=0)
    env.reset(seed=0)
    far = render_frame(env.world)
    road_rows = far.shape[0] - 34
    assert near(far[:road_rows, -12:], EXIT, 0).any()  # the arrow at the right edge
    assert not near(far[:road_rows, :-12], EXIT, 0).any()
    close = render_frame(env.world, ahead=300.0)  # the exit at 250 m is in view
    exit_column = round((250.0 + 45.0) * 8.0)
    assert near(close[:road_rows, exit_column:], EXIT, 0).sum() > 1000
    assert not near(close[:road_rows, : exit_column - 2], EXIT, 0).any()


def test_the_panel_has_labels_a_legend_and_the_overlays():
    env = marl_highway.parallel_env(num_cars=4)
    env.reset(seed=0)
    plain = render_frame(env.world)
    panel = plain[-34:]
    assert near(panel, PANEL, 0).mean() > 0.5
    assert (panel.min(axis=2) > 180).sum() > 100  # the text (anti-aliased)
    ramp = [tuple(c) for c in panel.reshape(-1, 3)]
    assert any(c[0] > 200 and c[1] < 80 for c in ramp) and any(c[1] > 160 for c in ramp)
    x = env.world.state[0, 0]
    line = Overlay(np.array([[x, 1.0], [x + 40.0, 1.0]]), (0, 230, 255), 2, "plan")
    drawn = render_frame(env.world, overlays=[line])
    assert near(drawn[:-34], (0, 230, 255), 0).sum() >= 2 * 40 * 8  # 40 m at 8 px/m, 2 px
    assert near(drawn[-34:], (0, 230, 255), 0).any()  # listed in the legend
    assert not near(plain, (0, 230, 255), 0).any()


def test_run_draws_the_truck_plan_on_the_gif(tmp_path):
    from PIL import Image

    from coupling.cli import main

    gif = tmp_path / "overlay.gif"
    argv = ["run", "--cars", "4", "--max-time", "1", "--gif", str(gif),
            "--overlay", "plan,predictions"]  # fmt: skip
    assert main(argv) == 0
    with Image.open(gif) as image:
        image.seek(3)
        frame = np.asarray(image.convert("RGB"))
    assert near(frame, (0, 230, 255)).sum() > 50 and near(frame, (240, 90, 240)).sum() > 50
    assert main(["run", "--overlay", "plan"]) == 2  # without --gif there is nothing to draw on
    with pytest.raises(SystemExit):
        main(["run", "--gif", str(gif), "--overlay", "plan,halo"])


@pytest.mark.skipif(not README_GIF.exists(), reason="no committed GIF")
def test_the_readme_gif_shows_markings_the_truck_and_the_exit():
    from PIL import Image

    with Image.open(README_GIF) as image:
        frames = []
        for index in (0, image.n_frames // 2, image.n_frames - 1):
            image.seek(index)
            frames.append(np.asarray(image.convert("RGB")))
    for index, frame in enumerate(frames):
        road = frame[:-34]
        assert line_groups(near(road, MARKING, 6)) == 4  # three lanes: four lines
        assert near(road, TRACTOR).sum() > 100 and near(road, TRAILER).sum() > 300
        assert near(road, EXIT).sum() > 20  # the strip, or the arrow while out of view
        if index > 0:  # the first frame is drawn before the truck's first plan
            assert near(road, (0, 230, 255)).sum() > 20  # the truck's plan


def test_human_mode_opens_a_window_and_updates_it():
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import warnings

    env = marl_highway.parallel_env(num_cars=2, render_mode="human")
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # Agg cannot show a window
        env.render()
        figure = env._figure
        first = figure.axes[0].images[0].get_array().copy()
        env.step({a: np.array([0.0, 4.0]) for a in env.agents})
    assert env._figure is figure and len(figure.axes[0].images) == 1
    assert not np.array_equal(first, figure.axes[0].images[0].get_array())
    env.close()


@pytest.mark.parametrize("num_lanes", [2, 3, 6])
def test_every_frame_renders_wherever_the_truck_is_and_at_any_scale(num_lanes):
    """Dashes, posts and the exit strip start at fractional columns near the frame's edges;
    every such frame must render (a dash from column 959.4 once gave a box with x0 > x1)."""
    from dataclasses import replace

    from hypothesis import given, settings
    from hypothesis import strategies as st

    env = marl_highway.parallel_env(num_cars=4, num_lanes=num_lanes)
    env.reset(seed=0)
    world = env.world

    @settings(max_examples=300, deadline=None, derandomize=True)
    @given(
        x=st.floats(-50.0, 400.0),
        fraction=st.sampled_from([0.0, 0.01, 0.4, 0.5, 0.6, 0.99]),
        scale=st.sampled_from([1.0, 2.5, 3.3, 7.7, 8.0, 12.0]),
        behind=st.floats(5.0, 80.0),
        ahead=st.floats(5.0, 120.0),
    )
    def renders(x, fraction, scale, behind, ahead):
        state = world.state.copy()
        # a joint whose frame edge falls ``fraction`` of a pixel after a dash's start
        state[:, 0] += np.floor(x * scale) / scale + fraction / scale - state[0, 0]
        moved = replace(world, state=state)
        frame = render_frame(moved, pixels_per_metre=scale, behind=behind, ahead=ahead)
        assert frame.shape[1] == round((behind + ahead) * scale) and frame.dtype == np.uint8

    renders()


def test_every_frame_of_whole_episodes_renders_to_a_gif(tmp_path):
    """Several seeds, the whole episode, past the exit and after cars crash or leave."""
    from PIL import Image

    from marl_highway import save_gif

    for seed in range(3):
        env = marl_highway.parallel_env(num_cars=10, render_mode="rgb_array")
        env.reset(seed=seed)
        frames = [env.render()]
        while env.agents:
            env.step({agent: np.array([0.0, 0.5]) for agent in env.agents})
            frames.append(env.render())
        front = env.world.state[0, 0] + env.world.front_length[0]
        assert front > env.config.road.exit_position  # drove to the exit strip and past it
        path = save_gif(frames, tmp_path / f"episode_{seed}.gif", fps=5)
        with Image.open(path) as image:
            assert image.n_frames == len(frames)
