"""The truck's nonlinear MPCs (paper Sec. IV): keep lane, change left, change right.

One CasADi NLP per controller ``j in {nc, lc, rc}``, built once from SX expressions and
solved with IPOPT (``nlpsol``); parameterised by the initial state, the references, the
previous input and the predicted trajectories of the surrounding vehicles.

Decision vector (stage-major, so that warm starts shift stage by stage)::

    w = [x_0 .. x_N (5 each), u_0 .. u_{N-1} (2 each), s_1 .. s_N (M each)]

with ``x = [p_x, p_y, v_x, theta_1, theta_2]``, ``u = [delta, a]`` and ``s >= 0`` the slacks of
the ``M`` collision constraints of each stage (the paper's ``-lambda``).

Objective (eq. 13)::

    sum_{k<N} stage_cost(x_k, u_k, u_{k-1}) + ||x_N - x_r||_P^2 + sum_k (q_s ||s_k||^2 + q_l 1's_k)

``stage_cost`` is ``marl_highway.stage_cost``: ``Q = diag(0, q_y, q_v, 0, 0)``,
``R = diag(q_a, q_delta)`` and the comfort term ``R_d`` on ``u_k - u_{k-1}`` (``u_{-1}`` the
previous applied input). ``P`` solves the discrete algebraic Riccati equation of the RK4 model
linearised at the reference. The linear slack weight ``q_l`` makes the penalty exact: slacks
stay zero whenever the constraints can be met.

Constraints at stages ``k = 1 .. N``:

* ``nc`` (keep lane): ``p_x - p_leader_rear + l_1 + d_s + T_s v_x - s_0 <= 0`` against the
  predicted rear of the leader in the current lane (the paper's eq. with the leader's rear,
  since its reference point is its centre), and ``band_low - p_y - s_1 <= 0``,
  ``p_y - band_high - s_2 <= 0``: the truck's maximum lateral span ``d_w`` inside the
  current lane, ``[lane_low + d_w, lane_high - d_w]``. Just after a lane change the truck is
  not yet inside its new lane's band, so the band starts at the truck and narrows to the
  lane over ``funnel_steps`` stages (``lane_band``).
* ``lc``/``rc`` (change lane): for each vehicle ``i`` in ``M_v^j`` (up to ``current_lane_vehicles``
  ahead in the current lane and ``target_lane_vehicles`` nearest in the target lane) the
  tanh-smoothed lateral boundary::

      y~_i = a0/2 (tanh(p_x - p_x,i + a1) + tanh(p_x,i - p_x + a2)) + a3
      beta_i (y~_i - p_y) + d_w - s_i <= 0
      beta_i (y~_i - p_y - l_1 sin(theta_1)) + d_w - s_i <= 0

  the second row for the tractor's front, which swings into the target lane ahead of the
  joint (``d_w`` is the half width plus a margin, so a yawed tractor would otherwise cut
  into a car ahead in the target lane);

  ``beta_i = +1`` keeps the truck above ``y~_i`` (vehicle on its right), ``-1`` below it.
  The tanh pair is ~2 while the footprints overlap longitudinally and ~0 outside, so:
  ``a1 = l_1 + rear_i + d_s + T_s v_x0`` (truck front to vehicle rear, with the keep-lane
  headway margin) and ``a2 = l_2 + front_i + d_rear`` (vehicle front to trailer rear);
  ``a3`` is the harmless bound outside the window (the road bound beyond which ``p_y`` cannot
  go anyway) and ``a0 + a3`` the vehicle's near edge plus ``d_y``: ``y_i + w_i/2 + d_y`` for
  ``beta = +1``, ``y_i - w_i/2 - d_y`` for ``beta = -1``. Vehicles in the current lane get
  the sign that asks the truck to be in the target lane while it overlaps them; target-lane
  vehicles the sign that keeps it in its own. Our ``d_w`` stands outside ``beta`` (the paper
  writes it inside), so that it widens the gap for either sign. Invalid predictions get
  ``a0 = 0``.
* Everywhere: ``p_y`` within the road's edges shrunk by ``d_w``; ``0 <= v_x <= max_speed``;
  ``|theta_1|, |theta_2| <= max_heading``; steering and
  acceleration limits.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import casadi
import numpy as np

from marl_highway.config import (
    CostWeights,
    RoadConfig,
    TruckConfig,
    check_integers,
    check_numbers,
)
from marl_highway.costs import stage_cost
from marl_highway.dynamics import rk4_step, truck_derivatives, truck_ode
from policies.prediction import Prediction

logger = logging.getLogger(__name__)

NX, NU = 5, 2
SUCCESS_STATUSES = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level"})


class Maneuver(str, Enum):
    """The three controllers."""

    KEEP = "nc"
    LEFT = "lc"
    RIGHT = "rc"

    @property
    def lane_offset(self) -> int:
        return {"nc": 0, "lc": 1, "rc": -1}[self.value]


@dataclass(frozen=True)
class MPCConfig:
    """Tuning of the truck's MPCs. SI units; see the module docstring for the symbols."""

    horizon: int = 30
    """``N``, steps of the horizon."""
    dt: float = 0.2
    """Step of the horizon in s (the env's ``dt``)."""
    cost: CostWeights = field(default_factory=CostWeights)
    """``Q``, ``R`` and ``R_d`` (shared with the env's reward)."""
    slack_weight: float = 1e4
    """``q_s`` on squared slacks."""
    slack_linear_weight: float = 1e3
    """``q_l`` on the slacks themselves (exact penalty)."""
    distance_margin: float = 2.0
    """``d_s`` in m, longitudinal margin ahead of the tractor."""
    time_headway: float = 0.5
    """``T_s`` in s, speed-dependent part of the longitudinal margin ahead."""
    rear_margin: float = 2.0
    """``d_rear`` in m between the trailer's rear and a vehicle behind it in the target lane."""
    lateral_margin: float = 0.3
    """``d_y`` in m kept laterally from a vehicle alongside."""
    funnel_steps: int = 15
    """Stages over which ``nc``'s lane band narrows from the truck's position to the lane."""
    window_sharpness: float = 0.3
    """1/m, slope of the tanh window edges: gentler than the paper's 1/m, so that the solver
    feels the way out of a window a few metres before it reaches the edge."""
    span_margin: float = 0.1
    """Added to the truck's half width to make ``d_w``, its maximum lateral span, in m."""
    max_speed: float = 20.0
    """m/s."""
    max_heading: float = 0.35
    """rad, bound on ``theta_1`` and ``theta_2``."""
    current_lane_vehicles: int = 2
    """Vehicles ahead in the current lane constrained by ``lc``/``rc``."""
    target_lane_vehicles: int = 4
    """Nearest vehicles in the target lane constrained by ``lc``/``rc``."""
    consider_range: float = 80.0
    """m; vehicles farther than this from the truck are not constrained."""
    max_iterations: int = 150
    """IPOPT ``max_iter``."""
    tolerance: float = 1e-4
    """IPOPT ``tol`` (a plan is re-solved 0.2 s later: more digits buy nothing)."""
    warm_mu_init: float = 1e-4
    """IPOPT ``mu_init`` when warm started."""
    warm_bound_push: float = 1e-6
    """IPOPT warm-start bound pushes and fractions."""

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon, int) and 2 <= self.horizon <= 200):
            raise ValueError(
                f"MPCConfig.horizon = {self.horizon!r} is not allowed; expected an integer 2..200"
            )
        positive = (
            "dt",
            "window_sharpness",
            "slack_weight",
            "distance_margin",
            "max_speed",
            "max_heading",
            "consider_range",
            "tolerance",
            "warm_mu_init",
            "warm_bound_push",
        )
        check_numbers(self, positive)
        margins = ("slack_linear_weight", "time_headway", "rear_margin", "lateral_margin")
        check_numbers(self, (*margins, "span_margin"), positive=False)
        counts = ("current_lane_vehicles", "target_lane_vehicles", "max_iterations")
        check_integers(self, (*counts, "funnel_steps"), 1)


# -- model ------------------------------------------------------------------------------------
def casadi_truck_ode(truck: TruckConfig):
    """The simulator's tractor-trailer model as a function of SX ``x (5)``, ``u (2)``."""

    def ode(x, u):
        return casadi.vertcat(
            *truck_derivatives(
                *casadi.vertsplit(x), *casadi.vertsplit(u), truck.l1, truck.l2, xp=casadi
            )
        )

    return ode


def linearised_model(truck: TruckConfig, speed: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``A (5, 5)``, ``B (5, 2)`` of the RK4 step linearised at straight driving at ``speed``."""
    x = casadi.SX.sym("x", NX)
    u = casadi.SX.sym("u", NU)
    step = rk4_step(casadi_truck_ode(truck), x, u, dt)
    jacobians = casadi.Function(
        "linearisation", [x, u], [casadi.jacobian(step, x), casadi.jacobian(step, u)]
    )
    a, b = jacobians(np.array([0.0, 0.0, speed, 0.0, 0.0]), np.zeros(NU))
    return np.array(a), np.array(b)


def solve_dare(
    a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, tol: float = 1e-12
) -> np.ndarray:
    """The minimal positive semidefinite solution of the discrete algebraic Riccati equation

    ``P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA``, by value iteration from ``P = Q`` with
    squaring (doubling) steps. Works where unpenalised, uncontrollable integrator modes (the
    truck's ``p_x``) make the classical stabilising solution undefined.
    """
    p = q.copy()
    for _ in range(100000):
        gain = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
        nxt = q + a.T @ p @ (a - b @ gain)
        nxt = 0.5 * (nxt + nxt.T)
        if np.max(np.abs(nxt - p)) <= tol * max(1.0, np.max(np.abs(nxt))):
            return nxt
        p = nxt
    raise RuntimeError("the Riccati iteration did not converge")


def riccati_residual(p: np.ndarray, a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray):
    """Max-abs residual of the DARE for ``P``."""
    gain = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    return float(np.max(np.abs(q + a.T @ p @ a - a.T @ p @ b @ gain - p)))


def terminal_weights(cost: CostWeights) -> tuple[np.ndarray, np.ndarray]:
    """``Q (5, 5)`` and ``R (2, 2)`` (input order ``[delta, a]``) of eq. 13."""
    q = np.diag([0.0, cost.lateral, cost.speed, 0.0, 0.0])
    r = np.diag([cost.steer, cost.accel])
    return q, r


# -- one controller ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Solution:
    """One controller's solve.

    Attributes:
        states: ``(N + 1, 5)`` planned states.
        inputs: ``(N, 2)`` planned inputs.
        slacks: ``(N, M)`` slacks of the collision constraints (>= 0).
        cost: objective value (inf when the solve failed).
        status: IPOPT's return status, or why no solve was made.
        iterations: IPOPT iterations.
        success: status is success or acceptable and everything is finite.
        solve_time: wall time of the solve in s.
        primal, lam_x, lam_g: IPOPT's primal and dual vectors (for warm starts).
    """

    states: np.ndarray
    inputs: np.ndarray
    slacks: np.ndarray
    cost: float
    status: str
    iterations: int
    success: bool
    solve_time: float
    primal: np.ndarray
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None


class LaneController:
    """The NLP of one maneuver, built once and solved many times.

    Picklable: the CasADi solver is rebuilt on first use after unpickling.
    """

    def __init__(
        self,
        maneuver: Maneuver,
        road: RoadConfig,
        truck: TruckConfig,
        config: MPCConfig | None = None,
    ) -> None:
        self.maneuver = Maneuver(maneuver)
        self.road = road
        self.truck = truck
        self.config = MPCConfig() if config is None else config
        self.num_constraints = (
            3
            if self.maneuver is Maneuver.KEEP
            else self.config.current_lane_vehicles + self.config.target_lane_vehicles
        )
        self.span = 0.5 * truck.width + self.config.span_margin
        # lane changes constrain two points of the truck per vehicle: the joint and the
        # tractor's front, which leads the swing into the target lane
        self.rows_per_stage = (
            self.num_constraints if self.maneuver is Maneuver.KEEP else 2 * self.num_constraints
        )
        a, b = linearised_model(truck, truck.reference_speed, self.config.dt)
        q, r = terminal_weights(self.config.cost)
        self.terminal_matrix = solve_dare(a, b, q, r)
        self._solvers: dict[str, Any] | None = None
        self.variable_bounds = self.bounds()  # the same for every solve

    # The solver holds C pointers; rebuild it where it is unpickled.
    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_solvers"] = None
        return state

    @property
    def num_per_stage_parameters(self) -> int:
        return 3 if self.maneuver is Maneuver.KEEP else 6 * self.num_constraints

    def expressions(self, states, inputs, slacks, x0, u_prev, y_ref, v_ref, per_stage):
        """Objective and constraint blocks of the NLP for symbolic arguments of any CasADi
        type (SX here; the benchmark feeds ``casadi.Opti`` MX variables to compare).

        ``states (5, N+1)``, ``inputs (2, N)``, ``slacks (M, N)``, ``x0 (5)``, ``u_prev (2)``,
        scalars ``y_ref``, ``v_ref`` and ``per_stage (P, N)``. Returns ``(objective,
        equalities, inequalities)``; equalities ``== 0``, inequalities ``<= 0``.
        """
        cfg = self.config
        n, m = cfg.horizon, self.num_constraints
        ode = casadi_truck_ode(self.truck)
        objective = 0
        previous = u_prev
        for k in range(n):
            objective += stage_cost(
                states[1, k],
                states[2, k],
                inputs[0, k],
                inputs[1, k],
                previous[0],
                previous[1],
                y_ref,
                v_ref,
                cfg.cost,
            )
            previous = inputs[:, k]
        terminal_error = states[:, n] - casadi.vertcat(0, y_ref, v_ref, 0, 0)
        objective += casadi.bilin(self.terminal_matrix, terminal_error, terminal_error)
        objective += cfg.slack_weight * casadi.sumsqr(slacks)
        objective += cfg.slack_linear_weight * casadi.sum1(casadi.sum2(slacks))

        equalities = [states[:, 0] - x0]
        equalities += [
            states[:, k + 1] - rk4_step(ode, states[:, k], inputs[:, k], cfg.dt) for k in range(n)
        ]
        inequalities = []
        sharp = cfg.window_sharpness
        for k in range(n):
            p_x, p_y, v_x = states[0, k + 1], states[1, k + 1], states[2, k + 1]
            front_y = p_y + self.truck.l1 * casadi.sin(states[3, k + 1])
            s = slacks[:, k]
            if self.maneuver is Maneuver.KEEP:
                leader_rear, lane_low, lane_high = (per_stage[c, k] for c in range(3))
                headway = self.truck.l1 + cfg.distance_margin + cfg.time_headway * v_x
                inequalities.append(
                    casadi.vertcat(
                        p_x - leader_rear + headway - s[0],
                        lane_low - p_y - s[1],
                        p_y - lane_high - s[2],
                    )
                )
                continue
            rows = []
            for i in range(m):
                px_i, a0, a1, a2, a3, beta = (per_stage[6 * i + c, k] for c in range(6))
                window = casadi.tanh(sharp * (p_x - px_i + a1)) + casadi.tanh(
                    sharp * (px_i - p_x + a2)
                )
                boundary = 0.5 * a0 * window + a3
                rows.append(beta * (boundary - p_y) + self.span - s[i])
                rows.append(beta * (boundary - front_y) + self.span - s[i])
            inequalities.append(casadi.vertcat(*rows))
        return objective, equalities, inequalities

    def ipopt_options(self, warm: bool) -> dict[str, Any]:
        """IPOPT options, silent; with ``warm`` the warm-start settings."""
        cfg = self.config
        options: dict[str, Any] = {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": False,
            "ipopt.max_iter": cfg.max_iterations,
            "ipopt.tol": cfg.tolerance,
            "ipopt.acceptable_tol": 10 * cfg.tolerance,
            "ipopt.acceptable_iter": 5,
            "error_on_fail": False,
        }
        if warm:
            push = cfg.warm_bound_push
            options.update(
                {
                    "ipopt.warm_start_init_point": "yes",
                    "ipopt.mu_init": cfg.warm_mu_init,
                    "ipopt.warm_start_bound_push": push,
                    "ipopt.warm_start_bound_frac": push,
                    "ipopt.warm_start_slack_bound_push": push,
                    "ipopt.warm_start_slack_bound_frac": push,
                    "ipopt.warm_start_mult_bound_push": push,
                }
            )
        return options

    def _build(self) -> dict[str, Any]:
        cfg = self.config
        n, m = cfg.horizon, self.num_constraints
        states = casadi.SX.sym("X", NX, n + 1)
        inputs = casadi.SX.sym("U", NU, n)
        slacks = casadi.SX.sym("S", m, n)
        x0 = casadi.SX.sym("x0", NX)
        u_prev = casadi.SX.sym("u_prev", NU)
        references = casadi.SX.sym("ref", 2)  # y_ref, v_ref
        y_ref, v_ref = casadi.vertsplit(references)
        per_stage = casadi.SX.sym("veh", self.num_per_stage_parameters, n)
        params = casadi.vertcat(x0, u_prev, references, casadi.vec(per_stage))
        objective, equalities, inequalities = self.expressions(
            states, inputs, slacks, x0, u_prev, y_ref, v_ref, per_stage
        )
        constraints = equalities + inequalities
        variables = casadi.vertcat(casadi.vec(states), casadi.vec(inputs), casadi.vec(slacks))
        problem = {"x": variables, "p": params, "f": objective, "g": casadi.vertcat(*constraints)}
        num_equalities = NX * (n + 1)
        num_inequalities = self.rows_per_stage * n
        return {
            "cold": casadi.nlpsol(
                f"mpc_{self.maneuver.value}_cold", "ipopt", problem, self.ipopt_options(False)
            ),
            "warm": casadi.nlpsol(
                f"mpc_{self.maneuver.value}_warm", "ipopt", problem, self.ipopt_options(True)
            ),
            "lbg": np.concatenate([np.zeros(num_equalities), np.full(num_inequalities, -np.inf)]),
            "ubg": np.zeros(num_equalities + num_inequalities),
        }

    @property
    def solvers(self) -> dict[str, Any]:
        if self._solvers is None:
            self._solvers = self._build()
        return self._solvers

    # -- parameters ---------------------------------------------------------------------------
    def stage_parameters(self, x0: np.ndarray, lane: int, prediction: Prediction) -> np.ndarray:
        """``(P, N)`` per-stage parameters from the prediction (see the module docstring)."""
        cfg = self.config
        n = cfg.horizon
        states, valid = prediction.states[1 : n + 1], prediction.valid[1 : n + 1]
        width = self.road.lane_width
        lanes = np.clip(np.floor(prediction.states[0, :, 1] / width), 0, self.road.num_lanes - 1)
        near = np.abs(prediction.states[0, :, 0] - x0[0]) <= cfg.consider_range
        near &= prediction.valid[0]
        vehicle_front = prediction.states[0, :, 0] + prediction.front_length
        if self.maneuver is Maneuver.KEEP:
            ahead = near & (lanes == lane) & (prediction.states[0, :, 0] > x0[0])
            rear = states[:, :, 0] - prediction.rear_length[None, :]
            rear = np.where(valid & ahead[None, :], rear, np.inf)
            leader_rear = rear.min(axis=1) if rear.shape[1] else np.full(n, np.inf)
            far = x0[0] + 1e4  # no leader: a constraint that never binds
            leader_rear = np.where(np.isfinite(leader_rear), leader_rear, far)
            return np.vstack([leader_rear, *self.lane_band(x0[1], lane)])

        target = lane + self.maneuver.lane_offset
        low, high = 0.0, self.road.width  # outside the window: the road's edges, never binding
        current = np.flatnonzero(near & (lanes == lane) & (vehicle_front > x0[0] - self.truck.l2))
        current = current[np.argsort(prediction.states[0, current, 0])][: cfg.current_lane_vehicles]
        in_target = np.flatnonzero(near & (lanes == target))
        truck_middle = x0[0] + 0.5 * (self.truck.l1 - self.truck.l2)
        distance = np.abs(prediction.states[0, in_target, 0] - truck_middle)
        in_target = in_target[np.argsort(distance, kind="stable")][: cfg.target_lane_vehicles]
        # Constraint rows in roster order, so that a vehicle keeps its row (and the warm
        # start its multipliers) from one step to the next.
        current = current[np.argsort(prediction.slots[current], kind="stable")]
        in_target = in_target[np.argsort(prediction.slots[in_target], kind="stable")]
        # Current-lane vehicles: the truck must be on the target side of them while overlapping.
        to_right = self.maneuver is Maneuver.RIGHT
        chosen = [(i, -1.0 if to_right else 1.0) for i in current]
        chosen += [(i, 1.0 if to_right else -1.0) for i in in_target]
        params = np.zeros((6 * self.num_constraints, n))
        params[0::6] = x0[0] - 1e4  # unused slots: far behind, a0 = 0
        params[4::6] = low - self.span
        params[5::6] = 1.0
        front_margin = cfg.distance_margin + cfg.time_headway * max(float(x0[2]), 0.0)
        for slot, (i, beta) in enumerate(chosen):
            y_i = states[:, i, 1]
            half_w = 0.5 * prediction.width[i]
            if beta > 0:
                a3 = low - self.span
                edge = y_i + half_w + cfg.lateral_margin
            else:
                a3 = high + self.span
                edge = y_i - half_w - cfg.lateral_margin
            rows = slice(6 * slot, 6 * slot + 6)
            params[rows] = np.stack(
                [
                    states[:, i, 0],
                    np.where(valid[:, i], edge - a3, 0.0),
                    np.full(n, self.truck.l1 + prediction.rear_length[i] + front_margin),
                    np.full(n, self.truck.l2 + prediction.front_length[i] + cfg.rear_margin),
                    np.full(n, a3),
                    np.full(n, beta),
                ]
            )
        return params

    def lane_band(self, p_y: float, lane: int) -> tuple[np.ndarray, np.ndarray]:
        """``nc``'s lateral band ``(N,)`` low and high for ``p_y`` at stages 1..N: the lane
        shrunk by ``d_w``, widened at first to take in a truck that is still outside it (just
        after a lane change) and narrowing linearly to the lane over ``funnel_steps``."""
        width = self.road.lane_width
        low = lane * width + self.span
        high = (lane + 1) * width - self.span
        fraction = np.minimum(np.arange(1, self.config.horizon + 1) / self.config.funnel_steps, 1.0)
        band_low = np.where(p_y < low, p_y + (low - p_y) * fraction, low)
        band_high = np.where(p_y > high, p_y + (high - p_y) * fraction, high)
        return band_low, band_high

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Variable bounds ``lbx, ubx``: the road's edges (lane limits are soft constraints,
        so a plan can start anywhere on the road), speed, heading, inputs, slacks >= 0."""
        cfg = self.config
        n, m = cfg.horizon, self.num_constraints
        state_low = np.array([-np.inf, self.span, 0.0, -cfg.max_heading, -cfg.max_heading])
        state_high = np.array(
            [np.inf, self.road.width - self.span, cfg.max_speed, cfg.max_heading, cfg.max_heading]
        )
        x_low = np.tile(state_low, n + 1)
        x_high = np.tile(state_high, n + 1)
        x_low[:NX], x_high[:NX] = -np.inf, np.inf  # the initial state is fixed by x0 alone
        u_limit = np.array([self.truck.max_steer, self.truck.max_accel])
        lbx = np.concatenate([x_low, np.tile(-u_limit, n), np.zeros(m * n)])
        ubx = np.concatenate([x_high, np.tile(u_limit, n), np.full(m * n, np.inf)])
        return lbx, ubx

    def references(self, lane: int, speed_reference: float) -> np.ndarray:
        target = lane + self.maneuver.lane_offset
        return np.array([self.road.lane_centre(target), speed_reference])

    # -- solving ------------------------------------------------------------------------------
    def unpack(self, primal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n, m = self.config.horizon, self.num_constraints
        x_end = NX * (n + 1)
        u_end = x_end + NU * n
        states = primal[:x_end].reshape(n + 1, NX)
        inputs = primal[x_end:u_end].reshape(n, NU)
        slacks = primal[u_end:].reshape(n, m)
        return states, inputs, slacks

    def initial_guess(self, x0: np.ndarray) -> np.ndarray:
        """A feasible-looking cold start: keep speed and heading straight for the horizon."""
        n, m = self.config.horizon, self.num_constraints
        states = self.rollout(np.asarray(x0, dtype=np.float64), np.zeros((n, NU)))
        return np.concatenate([states.ravel(), np.zeros(n * NU), np.zeros(n * m)])

    def _ode(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return truck_ode(x, u, self.truck.l1, self.truck.l2)

    def rollout(self, x0: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """States ``(N + 1, 5)`` of the model driven by ``inputs (N, 2)`` from ``x0``."""
        states = np.empty((inputs.shape[0] + 1, NX))
        states[0] = x0
        for k, u in enumerate(inputs):
            states[k + 1] = rk4_step(self._ode, states[k], u, self.config.dt)
        return states

    def shift(self, solution: Solution, x0: np.ndarray | None = None) -> Solution:
        """The previous solution moved one step on (paper's ``shift``): drop the first stage,
        pad the inputs with zero control and the slacks with zeros; the multipliers move
        likewise (padded with the last stage's). The states are the previous ones shifted and
        padded by applying zero control, or, given the measured ``x0``, the shifted inputs
        rolled out from it, so that the guess meets the dynamics exactly even when the truck
        followed another controller's plan."""
        n, m = self.config.horizon, self.num_constraints
        inputs = np.vstack([solution.inputs[1:], np.zeros((1, NU))])
        if x0 is None:
            last = rk4_step(self._ode, solution.states[-1], np.zeros(NU), self.config.dt)
            states = np.vstack([solution.states[1:], last])
        else:
            states = self.rollout(np.asarray(x0, dtype=np.float64), inputs)
        slacks = np.vstack([solution.slacks[1:], np.zeros((1, m))])
        primal = np.concatenate([states.ravel(), inputs.ravel(), slacks.ravel()])

        def shifted(blocks: np.ndarray, width: int, pad_last: bool) -> np.ndarray:
            stages = blocks.reshape(-1, width)
            pad = stages[-1:] if pad_last else np.zeros((1, width))
            return np.vstack([stages[1:], pad]).ravel()

        lam_x = lam_g = None
        if solution.lam_x is not None and solution.lam_g is not None:
            x_end, u_end = NX * (n + 1), NX * (n + 1) + NU * n
            lam_x = np.concatenate(
                [
                    shifted(solution.lam_x[:x_end], NX, False),
                    shifted(solution.lam_x[x_end:u_end], NU, False),
                    shifted(solution.lam_x[u_end:], m, False),
                ]
            )
            e_end = NX * (n + 1)
            lam_g = np.concatenate(
                [
                    solution.lam_g[:NX],
                    shifted(solution.lam_g[NX:e_end], NX, True),
                    shifted(solution.lam_g[e_end:], self.rows_per_stage, True),
                ]
            )
        return Solution(
            states=states,
            inputs=inputs,
            slacks=slacks,
            cost=np.inf,
            status="shifted",
            iterations=0,
            success=False,
            solve_time=0.0,
            primal=primal,
            lam_x=lam_x,
            lam_g=lam_g,
        )

    def solve(
        self,
        x0: np.ndarray,
        previous_input: np.ndarray,
        lane: int,
        speed_reference: float,
        prediction: Prediction,
        guess: Solution | None = None,
    ) -> Solution:
        """Solve the NLP for one prediction; never raises on a failed solve.

        ``guess`` (e.g. ``shift`` of the last solution) warm starts primal and dual
        variables; without it the solve starts cold from ``initial_guess``. A failed solve
        returns ``success=False`` and ``cost=inf`` with IPOPT's iterate, for the caller to
        fall back on.
        """
        if not np.all(np.isfinite(prediction.states[prediction.valid])):
            guess_primal = guess.primal if guess is not None else self.initial_guess(x0)
            return self._failure(guess_primal, "non-finite prediction", 0, 0.0)
        parameters = np.concatenate(
            [
                np.asarray(x0, dtype=np.float64),
                np.asarray(previous_input, dtype=np.float64),
                self.references(lane, speed_reference),
                self.stage_parameters(np.asarray(x0, dtype=np.float64), lane, prediction).ravel(
                    order="F"
                ),
            ]
        )
        lbx, ubx = self.variable_bounds
        solvers = self.solvers
        arguments = {
            "p": parameters,
            "lbx": lbx,
            "ubx": ubx,
            "lbg": solvers["lbg"],
            "ubg": solvers["ubg"],
        }
        if guess is not None and guess.lam_x is not None:
            solver = solvers["warm"]
            arguments.update(x0=guess.primal, lam_x0=guess.lam_x, lam_g0=guess.lam_g)
        else:
            solver = solvers["cold"]
            arguments["x0"] = guess.primal if guess is not None else self.initial_guess(x0)
        start = time.perf_counter()
        if not np.all(np.isfinite(parameters)):
            return self._failure(arguments["x0"], "non-finite parameters", 0, 0.0)
        try:
            result = solver(**arguments)
        except RuntimeError as error:  # CasADi raises on evaluation errors
            logger.debug("solver %s raised %s", self.maneuver.value, error)
            return self._failure(arguments["x0"], f"error: {error}", 0, time.perf_counter() - start)
        elapsed = time.perf_counter() - start
        stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
        iterations = int(stats.get("iter_count", 0))
        primal = np.array(result["x"]).ravel()
        cost = float(result["f"])
        finite = np.all(np.isfinite(primal)) and np.isfinite(cost)
        if status not in SUCCESS_STATUSES or not finite:
            return self._failure(primal if finite else arguments["x0"], status, iterations, elapsed)
        states, inputs, slacks = self.unpack(primal)
        return Solution(
            states=states,
            inputs=inputs,
            slacks=np.maximum(slacks, 0.0),
            cost=cost,
            status=status,
            iterations=iterations,
            success=True,
            solve_time=elapsed,
            primal=primal,
            lam_x=np.array(result["lam_x"]).ravel(),
            lam_g=np.array(result["lam_g"]).ravel(),
        )

    def _failure(
        self, primal: np.ndarray, status: str, iterations: int, elapsed: float
    ) -> Solution:
        states, inputs, slacks = self.unpack(np.asarray(primal, dtype=np.float64))
        return Solution(
            states=states,
            inputs=inputs,
            slacks=slacks,
            cost=np.inf,
            status=status,
            iterations=iterations,
            success=False,
            solve_time=elapsed,
            primal=np.asarray(primal, dtype=np.float64),
        )
