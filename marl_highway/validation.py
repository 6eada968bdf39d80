"""Validation helpers shared by every configuration in every layer.

Each raises ``ConfigError`` (a ``ValueError``) with one message form: ``Owner.name = value is
not allowed; expected ...``, naming the argument, the value and what is allowed, each also a
field of the error. ``owner`` is the class (or function) whose argument is checked; pass
``""`` for a bare argument name.
"""

from __future__ import annotations

import math
from collections.abc import Iterable


def _label(owner: str, name: str) -> str:
    return f"{owner}.{name}" if owner else name


class ConfigError(ValueError):
    """A value that is not allowed: ``owner`` (the class or function, ``""`` for a bare
    argument), the argument ``name``, the ``value`` and what is ``allowed``, as fields (a
    command line maps ``name`` to its flag) and in the message."""

    def __init__(self, owner: str, name: str, value: object, allowed: str) -> None:
        super().__init__(f"{_label(owner, name)} = {value!r} is not allowed; {allowed}")
        self.owner, self.name, self.value, self.allowed = owner, name, value, allowed


def require(condition: bool, owner: str, name: str, value: object, allowed: str) -> None:
    """Raise ``ConfigError`` naming ``owner.name``, ``value`` and ``allowed`` unless
    ``condition`` holds."""
    if not condition:
        raise ConfigError(owner, name, value, allowed)


def is_number(value: object) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def check_number(
    owner: str,
    name: str,
    value: object,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    strict: bool = False,
) -> None:
    """``value`` is a finite number within ``[minimum, maximum]`` (``strict``: above
    ``minimum``)."""
    ok = is_number(value)
    if ok and minimum is not None:
        ok = value > minimum if strict else value >= minimum
    if ok and maximum is not None:
        ok = value <= maximum
    parts = []
    if minimum is not None:
        parts.append(f"{'>' if strict else '>='} {minimum:g}")
    if maximum is not None:
        parts.append(f"<= {maximum:g}")
    rule = " and ".join(parts)
    require(ok, owner, name, value, f"expected a finite number{' ' + rule if rule else ''}")


def check_numbers(config: object, names: Iterable[str], *, positive: bool = True) -> None:
    """The fields ``names`` of the dataclass ``config`` are finite numbers, > 0
    (``positive``) or >= 0."""
    owner = type(config).__name__
    for name in names:
        check_number(owner, name, getattr(config, name), minimum=0.0, strict=positive)


def check_integer(
    owner: str, name: str, value: object, minimum: int, maximum: int | None = None
) -> None:
    """``value`` is an int (not a bool) from ``minimum`` to ``maximum``."""
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= minimum
    if ok and maximum is not None:
        ok = value <= maximum
    allowed = (
        f"expected an integer >= {minimum}"
        if maximum is None
        else f"expected an integer from {minimum} to {maximum}"
    )
    require(ok, owner, name, value, allowed)


def check_integers(config: object, names: Iterable[str], minimum: int) -> None:
    """The fields ``names`` of the dataclass ``config`` are integers >= ``minimum``."""
    owner = type(config).__name__
    for name in names:
        check_integer(owner, name, getattr(config, name), minimum)


def check_interval(owner: str, name: str, value: object, low: float, high: float) -> None:
    """``value`` is a pair ``(a, b)`` of finite numbers with ``low <= a <= b <= high``."""
    ok = (
        isinstance(value, tuple)
        and len(value) == 2
        and all(is_number(v) for v in value)
        and low <= value[0] <= value[1] <= high
    )
    require(
        ok,
        owner,
        name,
        value,
        f"expected a pair (low, high) with {low:g} <= low <= high <= {high:g}",
    )


def check_choice(owner: str, name: str, value: object, choices: Iterable[object]) -> None:
    """``value`` is one of ``choices``."""
    choices = tuple(choices)
    require(
        value in choices,
        owner,
        name,
        value,
        "expected one of " + ", ".join(repr(c) for c in choices),
    )


def check_choices(owner: str, name: str, values: object, choices: Iterable[object]) -> None:
    """``values`` is a non-empty tuple of distinct members of ``choices``."""
    choices = tuple(choices)
    require(
        isinstance(values, tuple) and len(values) > 0,
        owner,
        name,
        values,
        "expected one or more of " + ", ".join(repr(c) for c in choices),
    )
    for value in values:
        check_choice(owner, name, value, choices)
    require(len(set(values)) == len(values), owner, name, values, "expected each one once")
