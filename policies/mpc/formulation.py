"""The NLP of one controller in CasADi: with ``codegen``, which compiles its functions, the
only CasADi code of the planner.

Objective and constraints as documented in ``policies.mpc``; the per-stage parameters are read
by name through ``StageLayout``, the decision vector is laid out by ``DecisionLayout``.
"""

from __future__ import annotations

import functools
from typing import Any

import casadi
import numpy as np

from marl_highway.config import TruckConfig
from marl_highway.costs import stage_cost
from marl_highway.dynamics import rk4_step, truck_derivatives
from marl_highway.validation import require
from policies.mpc.codegen import compiled_library, warn_interpreted
from policies.mpc.config import NU, NX, LaneProblem, Maneuver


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


def expressions(
    problem: LaneProblem,
    terminal_matrix: np.ndarray,
    states,
    inputs,
    slacks,
    x0,
    u_prev,
    y_ref,
    v_ref,
    per_stage,
    previous_inputs=None,
):
    """Objective and constraint blocks of the NLP for symbolic arguments of any CasADi
    type (SX here; the benchmark feeds ``casadi.Opti`` MX variables to compare).

    ``states (5, N+1)``, ``inputs (2, N)``, ``slacks (M, N)``, ``x0 (5)``, ``u_prev (2)``,
    scalars ``y_ref``, ``v_ref`` and ``per_stage (P, N)``; ``previous_inputs (2, N)``, the
    input before each stage in the comfort term, defaults to ``[u_prev, u_0 .. u_{N-2}]``
    (the SQP passes decision variables of its own, ``policies.mpc.sqp``). Returns ``(objective,
    equalities, inequalities)``; equalities ``== 0``, inequalities ``<= 0``.
    """
    # Long by design: the NLP written out in the paper's order (objective, dynamics, the
    # constraints of each controller), so that it can be read against Sec. IV.
    cfg, truck, layout = problem.config, problem.truck, problem.stage_layout
    n = cfg.horizon
    ode = casadi_truck_ode(truck)
    objective = 0
    for k in range(n):
        if previous_inputs is not None:
            previous = previous_inputs[:, k]
        else:
            previous = u_prev if k == 0 else inputs[:, k - 1]
        objective += stage_cost(
            states[1, k],
            states[2, k],
            states[3, k],
            states[4, k],
            inputs[0, k],
            inputs[1, k],
            previous[0],
            previous[1],
            y_ref,
            v_ref,
            problem.cost,
        )
    terminal_error = states[:, n] - casadi.vertcat(0, y_ref, v_ref, 0, 0)
    objective += casadi.bilin(terminal_matrix, terminal_error, terminal_error)
    objective += cfg.slack_weight * casadi.sumsqr(slacks)
    objective += cfg.slack_linear_weight * casadi.sum1(casadi.sum2(slacks))

    equalities = [states[:, 0] - x0]
    equalities += [
        states[:, k + 1] - rk4_step(ode, states[:, k], inputs[:, k], problem.dt) for k in range(n)
    ]
    inequalities = []
    sharp = cfg.window_sharpness
    span = problem.span
    for k in range(n):
        p_x, p_y, v_x = states[0, k + 1], states[1, k + 1], states[2, k + 1]
        s = slacks[:, k]

        def parameter(name: str, vehicle: int = 0, stage: int = k):
            return per_stage[layout.row(name, vehicle), stage]

        if problem.maneuver is Maneuver.KEEP:
            headway = truck.l1 + cfg.distance_margin + cfg.time_headway * v_x
            inequalities.append(
                casadi.vertcat(
                    p_x - parameter("leader_rear") + headway - s[0],
                    parameter("band_low") - p_y - s[1],
                    p_y - parameter("band_high") - s[2],
                )
            )
            continue
        front_y = p_y + truck.l1 * casadi.sin(states[3, k + 1])
        rows = []
        for i in range(problem.num_constraints):
            px_i = parameter("p_x", i)
            window = casadi.tanh(sharp * (p_x - px_i + parameter("a1", i))) + casadi.tanh(
                sharp * (px_i - p_x + parameter("a2", i))
            )
            boundary = 0.5 * parameter("a0", i) * window + parameter("a3", i)
            beta = parameter("beta", i)
            rows.append(beta * (boundary - p_y) + span - s[i])
            rows.append(beta * (boundary - front_y) + span - s[i])
        inequalities.append(casadi.vertcat(*rows))
    return objective, equalities, inequalities


def ipopt_options(problem: LaneProblem, warm: bool) -> dict[str, Any]:
    """IPOPT options, silent; with ``warm`` the warm-start settings."""
    cfg = problem.config
    options: dict[str, Any] = {
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "ipopt.max_iter": cfg.max_iterations,
        "ipopt.tol": cfg.tolerance,
        "ipopt.acceptable_tol": 10 * cfg.tolerance,
        "ipopt.acceptable_iter": 5,
        "error_on_fail": False,
        "ipopt.linear_solver": cfg.linear_solver,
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


@functools.cache
def linear_solver_loads(linear_solver: str) -> bool:
    """Whether IPOPT can use ``linear_solver`` in this process: HSL's solvers are loaded at
    run time, and without their library IPOPT stops every solve with ``Invalid_Option``."""
    x = casadi.SX.sym("x")
    options = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False}
    probe = casadi.nlpsol(
        "linear_solver_probe",
        "ipopt",
        {"x": x, "f": (x - 1.0) ** 2},
        {**options, "ipopt.linear_solver": linear_solver},
    )
    probe(x0=0.0)
    return bool(probe.stats()["success"])


def check_linear_solver(linear_solver: str) -> None:
    """Raise ``ValueError`` naming ``MPCConfig.linear_solver`` unless IPOPT can use it."""
    require(
        linear_solver_loads(linear_solver),
        "MPCConfig",
        "linear_solver",
        linear_solver,
        "IPOPT cannot load it here (HSL's solvers need HSL's libhsl.so on the library path, "
        "e.g. in LD_LIBRARY_PATH); 'mumps' and 'spral' come with CasADi",
    )


def parameter_symbols(problem: LaneProblem) -> tuple:
    """The NLP's parameters as SX symbols, ``(x0 (5), u_prev (2), y_ref, v_ref, per_stage
    (P, N), params)``, ``params`` their vector ``[x0, u_prev, y_ref, v_ref,
    vec(per_stage)]`` (``per_stage`` column-major, stage by stage): one layout for every
    solver of the problem (IPOPT's here, the SQP's in ``policies.mpc.sqp``)."""
    x0 = casadi.SX.sym("x0", NX)
    u_prev = casadi.SX.sym("u_prev", NU)
    references = casadi.SX.sym("ref", 2)  # y_ref, v_ref
    y_ref, v_ref = casadi.vertsplit(references)
    per_stage = casadi.SX.sym("veh", problem.stage_layout.num_rows, problem.config.horizon)
    params = casadi.vertcat(x0, u_prev, references, casadi.vec(per_stage))
    return x0, u_prev, y_ref, v_ref, per_stage, params


def build_solvers(problem: LaneProblem, terminal_matrix: np.ndarray) -> dict[str, Any]:
    """The cold- and warm-start IPOPT solvers of the NLP and its constraint bounds;
    ``compiled`` says whether they evaluate the compiled functions (``MPCConfig.nlp_functions``).

    The parameter vector is ``[x0 (5), u_prev (2), y_ref, v_ref, vec(per_stage)]`` with
    ``per_stage`` flattened column-major (stage by stage).
    """
    cfg = problem.config
    check_linear_solver(cfg.linear_solver)  # again where an unpickled controller rebuilds
    n, m = cfg.horizon, problem.num_constraints
    states = casadi.SX.sym("X", NX, n + 1)
    inputs = casadi.SX.sym("U", NU, n)
    slacks = casadi.SX.sym("S", m, n)
    x0, u_prev, y_ref, v_ref, per_stage, params = parameter_symbols(problem)
    objective, equalities, inequalities = expressions(
        problem, terminal_matrix, states, inputs, slacks, x0, u_prev, y_ref, v_ref, per_stage
    )
    constraints = equalities + inequalities
    # stage-major blocks, matching DecisionLayout (CasADi's vec is column-major)
    variables = casadi.vertcat(casadi.vec(states), casadi.vec(inputs), casadi.vec(slacks))
    nlp = {"x": variables, "p": params, "f": objective, "g": casadi.vertcat(*constraints)}
    num_equalities = NX * (n + 1)
    num_inequalities = problem.rows_per_stage * n
    name = f"mpc_{problem.maneuver.value}"

    def ipopt(mode: str, functions: Any) -> Any:
        return casadi.nlpsol(
            f"{name}_{mode}", "ipopt", functions, ipopt_options(problem, mode == "warm")
        )

    cold = ipopt("cold", nlp)
    library = compiled_library(cold) if cfg.nlp_functions == "compiled" else None
    solvers = {"cold": cold, "warm": None}
    if library is not None:
        try:
            solvers = {mode: ipopt(mode, str(library)) for mode in ("cold", "warm")}
        except RuntimeError as error:  # e.g. a library of another architecture in the cache
            warn_interpreted(f"loading {library} failed ({str(error)[:300]})")
            library = None
    if library is None:
        solvers["warm"] = ipopt("warm", nlp)
    return {
        **solvers,
        "compiled": library is not None,
        "lbg": np.concatenate([np.zeros(num_equalities), np.full(num_inequalities, -np.inf)]),
        "ubg": np.zeros(num_equalities + num_inequalities),
    }
