"""Continuous-time vehicle models, written once for numpy arrays and CasADi symbols.

The ``*_derivatives`` functions take the state and input components separately and a math
namespace ``xp`` that provides ``sin``, ``cos`` and ``tan``: ``numpy`` for the simulator
(components of any broadcastable shape) or the ``casadi`` module for the MPC (SX scalars).
They return the time derivatives as a tuple in state order, so this module never imports
CasADi; the caller stacks them (``numpy.stack`` here, ``casadi.vertcat`` in the planner).

Tractor-trailer (paper eq. 3), state at the joint ``[p_x, p_y, v_x, theta_1, theta_2]``,
input ``[delta, a]``::

    dp_x = v_x                        dtheta_1 = v_x tan(delta) / (l_1 cos(theta_1))
    dp_y = v_x tan(theta_1)           dtheta_2 = v_x sin(theta_1 - theta_2) / (l_2 cos(theta_1))
    dv_x = a cos(theta_1)

Car (the same kinematic bicycle without the trailer), state ``[p_x, p_y, v_x, theta]``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np


def truck_derivatives(
    p_x: Any,
    p_y: Any,
    v_x: Any,
    theta_1: Any,
    theta_2: Any,
    delta: Any,
    accel: Any,
    l1: Any,
    l2: Any,
    xp: Any = np,
) -> tuple[Any, Any, Any, Any, Any]:
    """Time derivatives of the tractor-trailer state (m/s, m/s, m/s^2, rad/s, rad/s)."""
    del p_x, p_y  # the motion does not depend on where the truck is
    cos_1 = xp.cos(theta_1)
    return (
        v_x,
        v_x * xp.tan(theta_1),
        accel * cos_1,
        v_x * xp.tan(delta) / (l1 * cos_1),
        v_x * xp.sin(theta_1 - theta_2) / (l2 * cos_1),
    )


def car_derivatives(
    p_x: Any,
    p_y: Any,
    v_x: Any,
    theta: Any,
    delta: Any,
    accel: Any,
    wheelbase: Any,
    xp: Any = np,
) -> tuple[Any, Any, Any, Any]:
    """Time derivatives of the car state (m/s, m/s, m/s^2, rad/s).

    The car is the tractor of the truck model without a trailer: the first four components
    of ``truck_derivatives`` do not depend on the trailer, so they are taken from there.
    """
    return truck_derivatives(p_x, p_y, v_x, theta, theta, delta, accel, wheelbase, 1.0, xp)[:4]


def truck_ode(state: np.ndarray, control: np.ndarray, l1: Any, l2: Any) -> np.ndarray:
    """Numpy tractor-trailer model: ``state (..., 5)``, ``control (..., 2)`` -> ``(..., 5)``."""
    return np.stack(
        truck_derivatives(*np.moveaxis(state, -1, 0), *np.moveaxis(control, -1, 0), l1, l2),
        axis=-1,
    )


def car_ode(state: np.ndarray, control: np.ndarray, wheelbase: Any) -> np.ndarray:
    """Numpy car model: ``state (..., 4)``, ``control (..., 2)`` -> ``(..., 4)``."""
    return np.stack(
        car_derivatives(*np.moveaxis(state, -1, 0), *np.moveaxis(control, -1, 0), wheelbase),
        axis=-1,
    )


def vehicle_rows_ode(
    state_rows: np.ndarray,
    control_rows: np.ndarray,
    wheelbase: np.ndarray,
    trailer_wheelbase: np.ndarray,
) -> np.ndarray:
    """All vehicles at once in component-major layout: ``state_rows (5, V)``,
    ``control_rows (2, V)``, ``wheelbase (V,)`` = ``l_1`` or the car's wheelbase,
    ``trailer_wheelbase (V,)`` = ``l_2`` (any positive value for cars) -> ``(5, V)``.

    For a car the first four rows are exactly ``car_derivatives``; its fifth row is
    meaningless and the simulator resets ``theta_2 = theta_1`` after each step.
    """
    return np.stack(
        truck_derivatives(*state_rows, *control_rows, wheelbase, trailer_wheelbase), axis=0
    )


def rk4_step(ode: Callable[[Any, Any], Any], state: Any, control: Any, dt: float) -> Any:
    """One classical Runge-Kutta step of ``dx/dt = ode(x, u)`` with ``u`` held over ``dt``.

    Works for numpy arrays and CasADi expressions alike (it only adds and scales).
    """
    k1 = ode(state, control)
    k2 = ode(state + (0.5 * dt) * k1, control)
    k3 = ode(state + (0.5 * dt) * k2, control)
    k4 = ode(state + dt * k3, control)
    return state + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
