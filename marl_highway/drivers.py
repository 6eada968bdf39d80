"""The cars' drivers: the named columns of ``World.driver``, one driver's parameters, the
distribution they are drawn from at reset, and the sampler.

``DRIVER_FIELDS`` is the one definition of the column order; ``DRIVER[name]`` is a column's
index, e.g. ``world.driver[:, DRIVER["cooperativeness"]]``.
"""

from __future__ import annotations

from dataclasses import astuple, dataclass, fields
from typing import ClassVar

import numpy as np

from marl_highway.validation import check_interval, check_number, require


@dataclass(frozen=True)
class DriverParams:
    """One car's driver: IDM parameters and cooperativeness.

    The field order is the column order of ``World.driver`` (``DRIVER_FIELDS``).
    ``EXPONENT`` is the IDM acceleration exponent ``delta = 4``, the same for every driver.
    """

    EXPONENT: ClassVar[float] = 4.0

    desired_speed: float
    """IDM ``v0`` in m/s."""
    time_headway: float
    """IDM ``T`` in s."""
    jam_distance: float
    """IDM ``s0`` in m."""
    max_accel: float
    """IDM ``a`` in m/s^2."""
    comfort_decel: float
    """IDM ``b`` in m/s^2."""
    cooperativeness: float
    """``c`` in [0, 1]: how readily the car yields to the truck (``policies.idm``)."""

    def as_array(self) -> np.ndarray:
        """``(6,)`` float64 in ``DRIVER_FIELDS`` order."""
        return np.array(astuple(self), dtype=np.float64)


DRIVER_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(DriverParams))
"""Columns of ``World.driver``: IDM ``v0`` (m/s), ``T`` (s), ``s0`` (m), ``a`` (m/s^2),
``b`` (m/s^2) and the cooperativeness ``c`` in [0, 1]."""

DRIVER = {name: index for index, name in enumerate(DRIVER_FIELDS)}
"""Column index of each driver field."""


@dataclass(frozen=True)
class DriverDistribution:
    """Uniform ranges from which each car's driver parameters are drawn at reset.

    The paper writes ``phi = phi_mean + U(phi_min, phi_max)``; that is the uniform law on
    ``[phi_mean + phi_min, phi_mean + phi_max]``, which is what each pair here gives directly.
    One pair per ``DRIVER_FIELDS`` column, in that order.
    """

    desired_speed_factor: tuple[float, float] = (0.95, 1.1)
    """IDM desired speed ``v0`` as a multiple of the truck's reference speed (near it, so
    that the platoons stay around the truck)."""
    time_headway: tuple[float, float] = (0.8, 2.0)
    """IDM time headway ``T`` in s."""
    jam_distance: tuple[float, float] = (1.5, 4.0)
    """IDM jam distance ``s0`` in m."""
    max_accel: tuple[float, float] = (0.7, 2.0)
    """IDM maximum acceleration ``a`` in m/s^2."""
    comfort_decel: tuple[float, float] = (1.5, 3.0)
    """IDM comfortable deceleration ``b`` in m/s^2."""
    cooperativeness: tuple[float, float] = (0.0, 1.0)
    """Cooperativeness ``c`` in [0, 1]: how early a car yields to the truck."""
    cooperativeness_mean: float | None = None
    """None: ``c`` uniform over ``cooperativeness``; a number in (0, 1): ``c`` from a Beta
    law with that mean over the same range, of concentration 2 (the uniform's is 2 too)."""
    never_yield_share: float = 0.0
    """Share of the cars, drawn at random, whose ``c`` is 0: they never yield."""

    def __post_init__(self) -> None:
        limits = {
            "desired_speed_factor": (0.1, 5),
            "time_headway": (0.1, 10),
            "jam_distance": (0.0, 50),
            "max_accel": (0.05, 10),
            "comfort_decel": (0.05, 10),
            "cooperativeness": (0.0, 1.0),
        }
        for name, (low, high) in limits.items():
            check_interval("DriverDistribution", name, vars(self)[name], low, high)
        if self.cooperativeness_mean is not None:
            check_number(
                "DriverDistribution", "cooperativeness_mean", self.cooperativeness_mean,
                minimum=0, maximum=1,
            )  # fmt: skip
            require(
                0.0 < self.cooperativeness_mean < 1.0,
                "DriverDistribution",
                "cooperativeness_mean",
                self.cooperativeness_mean,
                "expected None (uniform) or a mean strictly between 0 and 1",
            )
        check_number(
            "DriverDistribution", "never_yield_share", self.never_yield_share, minimum=0, maximum=1
        )

    def expected(self, reference_speed: float) -> np.ndarray:
        """``(6,)`` float64: the law's mean driver in ``DRIVER_FIELDS`` order, ``v0`` in m/s
        for the truck's ``reference_speed`` m/s: what a predictor that knows the population,
        not the driver, assumes of every car (``EnvConfig.truck_observes_drivers`` False)."""
        ranges = self.ranges()
        mean = ranges.mean(axis=1)
        mean[DRIVER["desired_speed"]] *= reference_speed
        low, high = self.cooperativeness
        share = 0.5 if self.cooperativeness_mean is None else self.cooperativeness_mean
        cooperativeness = low + (high - low) * share
        mean[DRIVER["cooperativeness"]] = (1.0 - self.never_yield_share) * cooperativeness
        return mean

    def ranges(self) -> np.ndarray:
        """``(6, 2)`` low and high of each ``DRIVER_FIELDS`` column (``v0`` as a factor)."""
        names = [f.name for f in fields(self)][: len(DRIVER_FIELDS)]
        return np.array([vars(self)[name] for name in names], dtype=np.float64)


def sample_drivers(
    distribution: DriverDistribution, reference_speed: float, count: int, rng: np.random.Generator
) -> np.ndarray:
    """``(count, 6)`` driver parameters drawn from ``distribution``: uniformly, then (only
    when asked for, so that the default draws stay as they were) the cooperativeness from
    its Beta law and the cars that never yield."""
    ranges = distribution.ranges()
    drivers = rng.uniform(ranges[:, 0], ranges[:, 1], size=(count, len(DRIVER_FIELDS)))
    drivers[:, DRIVER["desired_speed"]] *= reference_speed
    low, high = distribution.cooperativeness
    if distribution.cooperativeness_mean is not None:
        mean = distribution.cooperativeness_mean
        drivers[:, DRIVER["cooperativeness"]] = low + (high - low) * rng.beta(
            2.0 * mean, 2.0 * (1.0 - mean), size=count
        )
    if distribution.never_yield_share > 0:
        never = rng.random(count) < distribution.never_yield_share
        drivers[never, DRIVER["cooperativeness"]] = 0.0
    return drivers
