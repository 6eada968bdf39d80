"""Algorithm 1 on a toy planner and predictor with a known fixed point (linear maps)."""

from __future__ import annotations

import numpy as np
import pytest

from coupling.dmpc import (
    CONVERGED,
    LOSS_INCREASED,
    MAX_ITERATIONS,
    SOLVER_FAILURE,
    DMPCConfig,
    blend_predictions,
    loss,
    predict_and_plan,
)
from policies import EgoPlan, Prediction, Solution

N = 5


def toy_prediction(level: float) -> Prediction:
    """One vehicle whose predicted states are all ``level``."""
    return Prediction(
        states=np.full((N + 1, 1, 4), level),
        valid=np.ones((N + 1, 1), dtype=bool),
        slots=np.array([1]),
        front_length=np.array([2.4]),
        rear_length=np.array([2.4]),
        width=np.array([1.9]),
        inputs=np.full((N, 1, 2), level),
    )


def toy_solution(level: float, success: bool = True) -> Solution:
    states, inputs = np.full((N + 1, 5), level), np.full((N, 2), level)
    return Solution(
        states=states,
        inputs=inputs,
        slacks=np.zeros((N, 1)),
        cost=level**2 if success else np.inf,
        status="Solve_Succeeded" if success else "Infeasible_Problem_Detected",
        iterations=1,
        success=success,
        solve_time=0.001,
        primal=np.concatenate([states.ravel(), inputs.ravel()]),
    )


def linear_game(
    planner_gain: float, predictor_gain: float, planner_offset=1.0, predictor_offset=2.0
):
    """Planner: ego level = a * prediction level + b; predictor: level = c * ego level + d.

    The fixed point is ego* = (a d + b) / (1 - a c), prediction* = c ego* + d.
    """
    calls = {"plan": 0, "predict": 0}

    def plan_for(prediction: Prediction, warm) -> Solution:
        calls["plan"] += 1
        return toy_solution(planner_gain * prediction.states.mean() + planner_offset)

    def predict(plan: EgoPlan) -> Prediction:
        calls["predict"] += 1
        return toy_prediction(predictor_gain * plan.states.mean() + predictor_offset)

    return plan_for, predict, calls


def start(level: float = 0.0) -> EgoPlan:
    return EgoPlan(states=np.full((N + 1, 5), level), inputs=np.full((N, 2), level))


def test_converges_to_the_fixed_point():
    plan_for, predict, _ = linear_game(0.5, 0.5)
    config = DMPCConfig(max_iterations=200, tolerance=1e-6)
    result = predict_and_plan(plan_for, predict, start(), None, config)
    assert result.termination == CONVERGED
    fixed_point = (0.5 * 2.0 + 1.0) / (1 - 0.25)
    np.testing.assert_allclose(result.solution.states, fixed_point, atol=1e-4)
    assert np.all(np.diff(result.losses) < 0)  # the accepted iterates' losses decrease
    assert result.losses[-1] < 1e-6 <= result.losses[-2]


def test_default_weights_are_one_over_m_plus_one():
    assert DMPCConfig().weights(10) == (1 / 11, 1 / 11)
    assert DMPCConfig(ego_weight=0.3).weights(4) == (0.3, 0.2)
    config = DMPCConfig()
    assert (config.max_iterations, config.tolerance) == (15, 5.0)


def test_stops_at_p_max():
    plan_for, predict, calls = linear_game(0.5, 0.5)
    result = predict_and_plan(
        plan_for, predict, start(), None, DMPCConfig(max_iterations=3, tolerance=1e-12)
    )
    assert result.termination == MAX_ITERATIONS
    assert result.iterations == 4 and calls["plan"] == 4  # p = 0 .. p_max
    assert calls["predict"] == 5  # the initial prediction and one per iterate


def test_rising_loss_returns_the_plan_of_iterate_p():
    # an unstable game: the iterates run away and the loss grows
    plan_for, predict, _ = linear_game(-3.0, 3.0)
    config = DMPCConfig(max_iterations=15, tolerance=1e-9, ego_weight=1.0, prediction_weight=1.0)
    result = predict_and_plan(plan_for, predict, start(), None, config, keep_iterates=True)
    assert result.termination == LOSS_INCREASED
    assert result.losses[-1] > result.losses[-2]
    assert result.solution is result.plans[-2]  # the planning step before the rise
    assert len(result.losses) == 2  # it runs away at once; later rises: the scripted tests


def test_solver_failure_returns_the_last_good_plan():
    plan_for, predict, calls = linear_game(0.5, 0.5)

    def failing_second_time(prediction, warm):
        solution = plan_for(prediction, warm)
        return solution if calls["plan"] == 1 else toy_solution(0.0, success=False)

    result = predict_and_plan(
        failing_second_time, predict, start(), None, DMPCConfig(tolerance=1e-12)
    )
    assert result.termination == SOLVER_FAILURE
    assert result.solution.success and result.iterations == 2


def test_first_plan_accepted_when_already_consistent():
    # the initial plan is the fixed point: the first loss is below epsilon
    plan_for, predict, _ = linear_game(0.5, 0.5)
    fixed = (0.5 * 2.0 + 1.0) / 0.75
    result = predict_and_plan(plan_for, predict, start(fixed), None, DMPCConfig())
    assert result.termination == CONVERGED and result.iterations == 1


def test_loss_is_the_sum_of_four_norms():
    a, b = toy_prediction(1.0), toy_prediction(3.0)
    # 24 predicted states and 10 inputs differ by 2; 30 ego states and 10 inputs by 1
    expected = np.sqrt(24 * 4) + np.sqrt(10 * 4) + np.sqrt(30 * 1) + np.sqrt(10 * 1)
    assert loss(a, b, start(1.0), start(0.0)) == pytest.approx(expected)


def test_blend_masks_invalid_vehicles():
    new, old = toy_prediction(2.0), toy_prediction(0.0)
    new.valid[3:] = False
    blended = blend_predictions(new, old, 0.25)
    assert np.all(blended.states[:3] == 0.5) and np.all(blended.states[3:] == 0.0)
    assert not blended.valid[3:].any()
    with pytest.raises(ValueError, match="same vehicles"):
        blend_predictions(new, toy_prediction(0.0).__class__(
            states=np.zeros((N + 1, 2, 4)), valid=np.ones((N + 1, 2), bool),
            slots=np.array([1, 2]), front_length=np.ones(2), rear_length=np.ones(2),
            width=np.ones(2)), 0.5)  # fmt: skip


def test_bad_config_names_the_field():
    with pytest.raises(ValueError, match="ego_weight"):
        DMPCConfig(ego_weight=0.0)
    with pytest.raises(ValueError, match="max_iterations"):
        DMPCConfig(max_iterations=-1)


def scripted_losses(monkeypatch, values):
    """Make Algorithm 1's losses ``values`` in turn (each as one component of four)."""
    import coupling.dmpc as dmpc

    sequence = iter(values)
    monkeypatch.setattr(dmpc, "loss_components", lambda *args: (next(sequence), 0.0, 0.0, 0.0))


def counting_planner():
    """A planner whose k-th solution has every state at level k (k = 1, 2, ...)."""
    count = {"plan": 0}

    def plan_for(prediction, warm):
        count["plan"] += 1
        return toy_solution(float(count["plan"]))

    return plan_for, count


def test_a_rise_after_several_falls_returns_the_plan_before_it(monkeypatch):
    scripted_losses(monkeypatch, [9.0, 8.0, 7.0, 7.5])
    plan_for, _ = counting_planner()
    result = predict_and_plan(plan_for, lambda plan: toy_prediction(0.0), start(), None,
                              DMPCConfig(tolerance=1.0), keep_iterates=True)  # fmt: skip
    assert result.termination == LOSS_INCREASED and result.iterations == 4
    assert result.losses == [9.0, 8.0, 7.0, 7.5]
    assert result.solution.states[0, 0] == 3.0  # the third plan: before the rise, not the first
    assert result.solution is result.plans[2]


def test_an_equal_loss_is_not_a_rise(monkeypatch):
    # "if L^p < L^{p+1}": strictly; an equal loss goes on to the next iterate
    scripted_losses(monkeypatch, [9.0, 8.0, 8.0, 0.5])
    plan_for, _ = counting_planner()
    result = predict_and_plan(plan_for, lambda plan: toy_prediction(0.0), start(), None,
                              DMPCConfig(tolerance=1.0))  # fmt: skip
    assert result.termination == CONVERGED and result.iterations == 4
    assert result.solution.states[0, 0] == 4.0


def test_a_late_solver_failure_returns_the_last_good_plan_not_the_first(monkeypatch):
    scripted_losses(monkeypatch, [9.0, 8.0, 7.0])
    plan_for, count = counting_planner()

    def failing_fourth_time(prediction, warm):
        solution = plan_for(prediction, warm)
        return solution if count["plan"] < 4 else toy_solution(0.0, success=False)

    result = predict_and_plan(failing_fourth_time, lambda plan: toy_prediction(0.0), start(),
                              None, DMPCConfig(tolerance=1.0))  # fmt: skip
    assert result.termination == SOLVER_FAILURE and result.iterations == 4
    assert result.solution.success and result.solution.states[0, 0] == 3.0
