"""PP-DMPC and DC-MPC trucks: diagnostics, black-box predictors, and a paired evaluation."""

from __future__ import annotations

import pickle
from dataclasses import replace

import numpy as np
import pytest

import marl_highway
from coupling import DCMPCPolicy, ModelPredictor, PPDMPCPolicy, make_policies
from marl_highway.runner import act_all
from policies import CooperativeIDMPolicy, DecisionConfig, keep_lane_plan
from tests.helpers import idm_policies, steps_with


def test_a_black_box_lambda_drives_a_whole_episode():
    env = marl_highway.parallel_env(num_cars=8)
    policies = idm_policies(env)

    def hold_speed(history, ego_plan):  # positions only
        rows = history[-1][1:]
        rows = rows[rows[:, marl_highway.OBS["present"]] > 0]
        time = env.config.dt * np.arange(ego_plan.horizon + 1)[:, None]
        x = rows[:, marl_highway.OBS["p_x"]] + rows[:, marl_highway.OBS["v_x"]] * time
        return np.stack([x, np.broadcast_to(rows[:, marl_highway.OBS["p_y"]], x.shape)], -1)

    policies["truck"] = PPDMPCPolicy(lambda history, plan: hold_speed(history, plan), env.config)
    result = marl_highway.run_episode(env, policies, seed=2)
    assert result.outcome in {"success", "missed_exit", "timeout"}
    assert result.steps == len(result.diagnostics) > 10


def test_pp_dmpc_reports_its_iterations_per_controller():
    env = marl_highway.parallel_env(num_cars=10)
    policies = make_policies(env.config, "pp-dmpc", "model", sigma=1.0)
    steps_with(policies, env, seed=0, steps=5)
    diagnostics = policies["truck"].diagnostics
    assert set(diagnostics.controllers) == {"nc", "lc", "rc"}
    assert diagnostics.controllers[diagnostics.decision].status != "not solved"
    for report in diagnostics.controllers.values():
        if report.status == "not solved":  # it could not win (DecisionConfig.skip_losing)
            assert report.iteration is None
            continue
        run = report.iteration
        assert 1 <= run.iterations <= 16
        assert len(run.losses) == run.iterations
        assert run.termination in {"converged", "loss increased", "p_max reached"}
        assert all(np.isfinite(run.losses))
        assert report.prediction is not None and report.plan.success


def counting_dc_mpc(env, conditioning="keep-lane", decision=None):
    calls = []
    model = ModelPredictor(env.config, sigma=0.0)

    def counting(history, plan):
        calls.append(plan)
        return model(history, plan)

    options = {} if decision is None else {"decision": decision}
    return DCMPCPolicy(counting, env.config, conditioning=conditioning, **options), calls


def test_dc_mpc_predicts_once_per_step_along_a_keep_lane_extrapolation():
    env = marl_highway.parallel_env(num_cars=6)
    truck, calls = counting_dc_mpc(env)
    observations, _ = env.reset(seed=1)
    truck.act(observations["truck"])
    assert len(calls) == 1  # one prediction for nc, lc and rc
    x0 = env.world.state[0]
    expected = keep_lane_plan(x0, truck.config.horizon, env.config.dt)
    np.testing.assert_allclose(calls[0].states, expected.states, atol=1e-5)  # float32 obs
    assert truck.diagnostics.iteration_reports() == []
    # every controller solved planned against the step's one prediction
    step_prediction = truck.coupling.step_prediction
    solved = [c for c in truck.diagnostics.controllers.values() if c.status != "not solved"]
    assert solved and all(c.prediction is step_prediction for c in solved)
    solve_all = DecisionConfig(skip_losing=False)
    previous, previous_calls = counting_dc_mpc(env, "previous-plan", solve_all)
    previous.act(observations["truck"])
    assert len(previous_calls) == 3  # one per controller, along its own plan


def test_dc_mpc_prediction_does_not_change_when_the_previous_plan_changes():
    env = marl_highway.parallel_env(num_cars=6)
    observations, _ = env.reset(seed=2)
    first, first_calls = counting_dc_mpc(env)
    second, second_calls = counting_dc_mpc(env)
    action = first.act(observations["truck"])
    second.act(observations["truck"])
    # a very different previous plan for the second truck
    for maneuver, solution in second.solutions.items():
        second.solutions[maneuver] = replace(solution, inputs=solution.inputs + 0.01)
    observations, *_ = env.step({a: np.zeros(2) for a in env.agents} | {"truck": action})
    first.act(observations["truck"])
    second.act(observations["truck"])
    np.testing.assert_array_equal(first_calls[-1].states, second_calls[-1].states)


def test_trucks_pickle_with_their_predictor_state():
    env = marl_highway.parallel_env(num_cars=6)
    policies = make_policies(env.config, "pp-dmpc", "model", sigma=0.5)
    observations = steps_with(policies, env, seed=4, steps=3)
    truck = policies["truck"]
    clone = pickle.loads(pickle.dumps(truck))
    np.testing.assert_array_equal(
        truck.act(observations["truck"]), clone.act(observations["truck"])
    )


# The first four scenario seeds, fixed before looking at any result, sigma_a = 0.1 (Table I's
# smallest noise). The same seeds for both controllers (paired design). Whether PP-DMPC costs
# less than DC-MPC is a claim about 100 scenarios; it is measured in docs/results, not here.
EVALUATION_SEEDS = tuple(range(4))


@pytest.fixture(scope="module")
def paired_results():
    results = {}
    for controller in ("dc-mpc", "pp-dmpc"):
        for seed in EVALUATION_SEEDS:
            env = marl_highway.parallel_env(num_cars=10)
            policies = make_policies(env.config, controller, "model", sigma=0.1)
            results[controller, seed] = marl_highway.run_episode(env, policies, seed=seed)
    return results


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
    for controller in ("dc-mpc-previous-plan", "pp-dmpc"):
        truck = make_policies(env.config, controller, "model", sigma=0.0)["truck"]
        actions[controller] = truck.act(observations["truck"])
        if controller == "pp-dmpc":
            # the first plan comes back when the first loss is below epsilon, or when the
            # second loss is above the first
            for run in truck.diagnostics.iteration_reports():
                first = run.iterations == 1 or (
                    run.iterations == 2 and run.termination == "loss increased"
                )
                assert first, run
    np.testing.assert_array_equal(actions["pp-dmpc"], actions["dc-mpc-previous-plan"])


def test_no_collisions_and_no_solver_crash_in_the_evaluation(paired_results):
    for (controller, seed), result in paired_results.items():
        assert result.outcome != "collision", (controller, seed)
        assert result.steps > 0


def test_an_env_with_its_own_dt_and_limits_is_planned_and_predicted_with_them():
    config = marl_highway.EnvConfig(
        dt=0.1,
        truck=marl_highway.TruckConfig(max_steer=0.01, max_accel=2.0),
        car=marl_highway.CarConfig(max_accel=3.0),
        scenario=marl_highway.ScenarioConfig(num_cars=6),
    )
    for controller in ("pp-dmpc", "dc-mpc", "dc-mpc-previous-plan", "mpc"):
        truck = make_policies(config, controller, "model", sigma=5.0)["truck"]
        for lane_controller in truck.controllers.values():
            problem = lane_controller.problem
            assert problem.dt == 0.1 and problem.truck.max_steer == 0.01
            _, ubx = lane_controller.variable_bounds
            inputs = ubx[problem.decision_layout.states_end : problem.decision_layout.inputs_end]
            assert inputs.reshape(-1, 2).max(axis=0).tolist() == [0.01, 2.0]
    env = marl_highway.HighwayEnv(config)
    observations, _ = env.reset(seed=0)
    truck = make_policies(config, "pp-dmpc", "model", sigma=5.0)["truck"]
    x0 = env.world.state[0]
    plan = keep_lane_plan(x0, truck.config.horizon, 0.1)
    prediction = truck.predictor(observations["truck"][None], plan)
    # huge noise, clipped at the cars' own limit of this env, not the default 4 m/s^2
    assert np.abs(prediction.inputs[..., 1]).max() == pytest.approx(3.0)
    # one predicted step is 0.1 s: position advances by the mean speed over it
    step = prediction.states[1, :, 0] - prediction.states[0, :, 0]
    speeds = 0.5 * (prediction.states[1, :, 2] + prediction.states[0, :, 2])
    np.testing.assert_allclose(step, 0.1 * speeds, rtol=1e-6)


def test_a_truck_built_without_a_seed_gives_the_same_episode_every_time():
    def cost():
        env = marl_highway.parallel_env(num_cars=6, max_time=2.0)
        policies = idm_policies(env)
        policies["truck"] = PPDMPCPolicy(ModelPredictor(env.config, sigma=0.5), env.config)
        truck = policies["truck"]
        observations, _ = env.reset(seed=0)
        while env.agents:  # the README's loop: no reset of the truck
            actions = act_all(policies, {a: observations[a] for a in env.agents})
            observations, _, _, _, infos = env.step(actions)
        total_cost = infos["truck"]["episode_summary"]["total_cost"]
        return total_cost, truck.predictor.rng.bit_generator.state

    assert cost() == cost()


def test_a_non_finite_prediction_is_its_own_counted_failure_logged_once(caplog):
    import logging

    from policies import constant_velocity_prediction

    env = marl_highway.parallel_env(num_cars=4, max_time=1.0)

    def broken(history, plan):
        prediction = constant_velocity_prediction(history, plan, env.config.dt)
        prediction.states[5, 0, 0] = np.nan
        return prediction

    truck = DCMPCPolicy(broken, env.config)
    policies = {a: truck if a == "truck" else CooperativeIDMPolicy(road=env.config.road)
                for a in env.possible_agents}  # fmt: skip
    with caplog.at_level(logging.WARNING, logger="policies.truck"):
        result = marl_highway.run_episode(env, policies, seed=0)
    assert result.steps == 5
    assert truck.prediction_failures == 5 * 3  # every step, nc, lc and rc
    assert truck.solver_failures == 0
    assert sum("non-finite states" in r.message for r in caplog.records) == 1


def test_a_malformed_prediction_is_named_before_the_planner_sees_it():
    env = marl_highway.parallel_env(num_cars=4)
    observations, _ = env.reset(seed=0)
    exact = ModelPredictor(env.config, sigma=0.0)

    def one_car_short(history, plan):
        prediction = exact(history, plan)
        return replace(prediction, states=prediction.states[:, 1:])

    truck = PPDMPCPolicy(one_car_short, env.config)
    truck.reset(seed=0)
    with pytest.raises(ValueError, match=r"Prediction whose states has shape \(31, 3, 4\)"):
        truck.act(observations["truck"])
    # the truck is still usable with a predictor that answers in shape
    fixed = PPDMPCPolicy(exact, env.config)
    fixed.reset(seed=0)
    assert np.all(np.isfinite(fixed.act(observations["truck"])))


def test_reports_and_results_print_short():
    env = marl_highway.parallel_env(num_cars=10, max_time=1.0)
    policies = make_policies(env.config, "pp-dmpc", "model", sigma=0.1)
    result = marl_highway.run_episode(env, policies, seed=0)
    assert len(repr(result)) < 1000
    assert len(repr(result.diagnostics[-1])) < 2000
    assert "controllers" not in repr(result.diagnostics[-1])


def test_controllers_that_cannot_win_are_skipped_and_the_decision_is_the_same():
    """On every step of a recorded episode (the same truck state before the step), the
    truck that skips the controllers whose known terms exceed the best total decides and
    acts exactly as the truck that solves all three."""
    import copy

    from coupling.tuning import Tuning
    from policies import DecisionConfig

    env = marl_highway.parallel_env(num_cars=10)
    skipping = Tuning(decision=DecisionConfig(skip_losing=True))
    policies = make_policies(env.config, "dc-mpc", "model", sigma=0.0, tuning=skipping)
    truck = policies["truck"]
    marl_highway.runner.reset_policies(env, policies, 3)
    observations, _ = env.reset(seed=3)
    skipped = 0
    while env.agents and env.world.time < 12.0:
        solving_all = copy.deepcopy(truck)
        solving_all.decision = replace(solving_all.decision, skip_losing=False)
        expected = solving_all.act(observations["truck"])
        actions = act_all(policies, observations)
        report = truck.diagnostics
        assert report.decision == solving_all.diagnostics.decision
        np.testing.assert_array_equal(actions["truck"], expected)
        assert report.statuses[report.decision] != "not solved"
        assert all(s != "not solved" for s in solving_all.diagnostics.statuses.values())
        skipped += sum(s == "not solved" for s in report.statuses.values())
        assert report.solver_failures == 0
        observations, *_ = env.step(actions)
    assert skipped > 10  # it did skip: the exit term makes keep-lane and change-left lose
