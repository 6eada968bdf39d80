"""PP-DMPC and DC-MPC trucks: diagnostics, black-box predictors, and a paired evaluation."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import marl_highway
from coupling import DCMPCPolicy, ModelPredictor, PPDMPCPolicy, make_policies
from marl_highway.runner import act_all
from tests.helpers import idm_policies


def test_a_black_box_lambda_drives_a_whole_episode():
    env = marl_highway.parallel_env(num_cars=8)
    policies = idm_policies(env)

    def hold_speed(history, ego_plan):  # positions only
        rows = history[-1][1:]
        rows = rows[rows[:, marl_highway.OBS["present"]] > 0]
        time = 0.2 * np.arange(ego_plan.horizon + 1)[:, None]
        x = rows[:, marl_highway.OBS["p_x"]] + rows[:, marl_highway.OBS["v_x"]] * time
        return np.stack([x, np.broadcast_to(rows[:, marl_highway.OBS["p_y"]], x.shape)], -1)

    policies["truck"] = PPDMPCPolicy(
        lambda history, plan: hold_speed(history, plan), env.config.road, env.config.truck
    )
    result = marl_highway.run_episode(env, policies, seed=2)
    assert result.outcome == "success"
    assert result.steps == len(result.diagnostics)


def test_pp_dmpc_reports_its_iterations_per_controller():
    env = marl_highway.parallel_env(num_cars=10)
    policies = make_policies(env.config, "pp-dmpc", "model", sigma=1.0, seed=0)
    observations, _ = env.reset(seed=0)
    for _ in range(5):
        observations, *_ = env.step(act_all(policies, observations))
    diagnostics = policies["truck"].diagnostics
    assert set(diagnostics.extra) == {"nc", "lc", "rc"}
    for run in diagnostics.extra.values():
        assert 1 <= run["iterations"] <= 16
        assert len(run["losses"]) == run["iterations"]
        assert run["termination"] in {"converged", "loss increased", "p_max reached"}
        assert all(np.isfinite(run["losses"]))


def test_dc_mpc_is_the_planner_with_one_prediction_per_controller():
    env = marl_highway.parallel_env(num_cars=6)
    calls = []
    model = ModelPredictor(env.config, sigma=0.0)

    def counting(history, plan):
        calls.append(plan)
        return model(history, plan)

    truck = DCMPCPolicy(counting, env.config.road, env.config.truck)
    observations, _ = env.reset(seed=1)
    truck.act(observations["truck"])
    assert len(calls) == 3  # nc, lc, rc in the middle lane
    assert truck.diagnostics.extra == {}


def test_trucks_pickle_with_their_predictor_state():
    env = marl_highway.parallel_env(num_cars=6)
    policies = make_policies(env.config, "pp-dmpc", "model", sigma=0.5, seed=4)
    observations, _ = env.reset(seed=4)
    for _ in range(3):
        observations, *_ = env.step(act_all(policies, observations))
    truck = policies["truck"]
    clone = pickle.loads(pickle.dumps(truck))
    np.testing.assert_array_equal(
        truck.act(observations["truck"]), clone.act(observations["truck"])
    )


# The first ten scenario seeds, fixed before looking at any result, sigma_a = 0.1 (Table I's
# smallest noise). The same seeds for both controllers (paired design).
EVALUATION_SEEDS = tuple(range(10))


@pytest.fixture(scope="module")
def paired_results():
    results = {}
    for controller in ("dc-mpc", "pp-dmpc"):
        for seed in EVALUATION_SEEDS:
            env = marl_highway.parallel_env(num_cars=10)
            policies = make_policies(env.config, controller, "model", sigma=0.1, seed=seed)
            results[controller, seed] = marl_highway.run_episode(env, policies, seed=seed)
    return results


def mean_cost(results, controller):
    return np.mean([results[controller, s].total_cost for s in EVALUATION_SEEDS])


@pytest.mark.xfail(
    strict=True,
    reason=(
        "Not reproduced on these seeds: with the paper's defaults (w = w_e = 1/11, epsilon = "
        "5) at sigma_a = 0.1 about 98% of Algorithm 1 runs stop at their first plan, which is "
        "DC-MPC's plan, so per scenario the costs mostly tie (seeds 0-9: PP-DMPC 0.15 higher "
        "on average; over the 100 seeds of docs/results it is 0.8% lower, carried by a few "
        "scenarios). Strict: if a change makes the claim hold, this fails and the marker goes."
    ),
)
def test_pp_dmpc_costs_less_than_dc_mpc_at_small_noise(paired_results):
    assert mean_cost(paired_results, "pp-dmpc") < mean_cost(paired_results, "dc-mpc")


def test_pp_dmpc_succeeds_at_least_as_often_as_dc_mpc(paired_results):
    success = {
        c: sum(paired_results[c, s].success for s in EVALUATION_SEEDS)
        for c in ("dc-mpc", "pp-dmpc")
    }
    assert success["pp-dmpc"] >= success["dc-mpc"], success


def test_pp_dmpc_acts_as_dc_mpc_when_algorithm_1_returns_its_first_plan():
    env = marl_highway.parallel_env(num_cars=10)
    observations, _ = env.reset(seed=5)
    actions = {}
    for controller in ("dc-mpc", "pp-dmpc"):
        truck = make_policies(env.config, controller, "model", sigma=0.0)["truck"]
        actions[controller] = truck.act(observations["truck"])
        if controller == "pp-dmpc":
            # the first plan comes back when the first loss is below epsilon, or when the
            # second loss is above the first
            for run in truck.diagnostics.extra.values():
                first = run["iterations"] == 1 or (
                    run["iterations"] == 2 and run["termination"] == "loss increased"
                )
                assert first, truck.diagnostics.extra
    np.testing.assert_array_equal(actions["pp-dmpc"], actions["dc-mpc"])


def test_no_collisions_and_no_solver_crash_in_the_evaluation(paired_results):
    for (controller, seed), result in paired_results.items():
        assert result.outcome != "collision", (controller, seed)
        assert result.steps > 0
