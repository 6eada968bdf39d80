"""The learned predictor: data from the world, deterministic training that learns, the
shipped weights' committed open-loop errors, its answer to the plan, clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import marl_highway
from coupling.learned import LearnedPredictor
from coupling.learned.dataset import PLAN_KINDS, load_dataset, scenario_samples
from coupling.learned.model import WEIGHTS, Network
from policies import EgoPlan, keep_lane_plan

RESULTS = Path(__file__).resolve().parent.parent / "docs" / "results" / "learned"
CONFIG = marl_highway.make_config()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Two scenarios' samples (every 15th step), as shards of a dataset folder."""
    folder = tmp_path_factory.mktemp("dataset")
    (folder / "shards").mkdir()
    for seed in (10_000, 10_001):
        np.savez_compressed(folder / "shards" / f"{seed}.npz", **scenario_samples(seed, 15))
    return folder


def test_the_dataset_is_the_world_s_answer_to_every_plan_and_repeats_exactly(tiny):
    data = load_dataset(tiny)
    kinds = data["kind"]
    assert set(kinds.tolist()) == set(range(len(PLAN_KINDS)))
    assert data["future_states"].shape[1:] == (31, 10, 4) and data["valid"].any()
    again = scenario_samples(10_000, 15)
    first = load_dataset(tiny, seeds=[10_000])
    for name, value in again.items():
        np.testing.assert_array_equal(value, first[name])  # same seed, same samples
    # the cars' answer depends on the plan: the perturbed plans move some car
    moves = np.abs(data["future_states"][kinds == 1, -1, :, 0]
                   - data["future_states"][kinds == 7, -1, :, 0])  # fmt: skip
    assert moves.max() > 0.5


def test_training_lowers_the_validation_loss_and_repeats_bit_for_bit(tiny):
    pytest.importorskip("torch")
    from coupling.learned.train import TrainConfig, train

    data = load_dataset(tiny)
    settings = TrainConfig(epochs=6, hidden=32, seed=1, validation_share=0.5)
    network, history = train(data, CONFIG, settings)
    assert min(history["validation_loss"][1:]) < history["validation_loss"][0]
    same, _ = train(data, CONFIG, settings)
    for a, b in zip(network.weights, same.weights, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.skipif(not (RESULTS / "open_loop.json").exists(), reason="no committed judgement")
def test_the_shipped_weights_reproduce_the_committed_open_loop_error(tmp_path):
    from coupling.learned.judge import judge

    committed = json.loads((RESULTS / "open_loop.json").read_text())
    seed = min(int(s) for s in committed["learned_ade_per_seed"])
    (tmp_path / "shards").mkdir()
    np.savez_compressed(tmp_path / "shards" / f"{seed}.npz", **scenario_samples(seed, 5))
    figures = judge(load_dataset(tmp_path), CONFIG, LearnedPredictor(CONFIG))
    expected = committed["learned_ade_per_seed"][str(seed)]
    assert figures["learned_ade_per_seed"][str(seed)] == pytest.approx(expected, rel=1e-9)


@pytest.mark.skipif(not WEIGHTS.exists(), reason="no shipped weights")
def test_a_merging_plan_moves_the_prediction_the_way_it_moves_the_true_cars(tiny):
    data = load_dataset(tiny)
    learned = LearnedPredictor(CONFIG)
    chosen, keep = PLAN_KINDS.index("deeper"), PLAN_KINDS.index("keep-lane")
    agree, moved = 0, 0
    for start in np.flatnonzero(data["kind"] == 0):
        observation = data["observation"][start]
        ends = {}
        for kind in (chosen, keep):
            index = start + kind
            plan = EgoPlan(data["plan_states"][index], data["plan_inputs"][index])
            prediction = learned(observation[None], plan)
            ends[kind] = dict(
                zip(prediction.slots.tolist(), prediction.states[-1, :, 0], strict=True)
            )
        for car in range(10):
            true_move = (data["future_states"][start + chosen, -1, car, 0]
                         - data["future_states"][start + keep, -1, car, 0])  # fmt: skip
            if abs(true_move) > 2.0 and car + 1 in ends[chosen]:
                moved += 1
                agree += np.sign(ends[chosen][car + 1] - ends[keep][car + 1]) == np.sign(true_move)
    assert moved >= 3 and agree / moved >= 0.75


@pytest.mark.skipif(not WEIGHTS.exists(), reason="no shipped weights")
def test_wrong_shapes_get_clear_errors():
    learned = LearnedPredictor(CONFIG)
    env = marl_highway.parallel_env(num_cars=4)
    observations, _ = env.reset(seed=0)
    plan = keep_lane_plan(env.world.state[0], 30, CONFIG.dt)
    prediction = learned(observations["truck"][None], plan)
    assert prediction.states.shape == (31, 4, 4) and np.all(np.isfinite(prediction.states))
    with pytest.raises(ValueError, match=r"LearnedPredictor.history .* expected \(H, K \+ 1, F\)"):
        learned(observations["truck"], plan)
    short = keep_lane_plan(env.world.state[0], 20, CONFIG.dt)
    with pytest.raises(ValueError, match="trained for N = 30"):
        learned(observations["truck"][None], short)
    with pytest.raises(ValueError, match=r"Network.features .* expected shape \(M, "):
        Network.load(WEIGHTS)(np.zeros((3, 5)))
