"""Checks every layer uses at its door: a config field against its rule, values against NaN and inf.

Errors name the field or key, its value and the rule, so that the fix is in the message.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from reboot_lerobot.errors import BadValueError


def require(ok: bool, field_name: str, value: object, rule: str) -> None:
    """Raise naming the field, its value and the rule it breaks (the fix is to meet the rule)."""
    if not ok:
        raise BadValueError(f"{field_name}={value!r} is invalid: it must be {rule}")


def finite(x: float | None) -> bool:
    return x is not None and math.isfinite(x)


# rule -> (test on a finite number, wording). Every rule refuses NaN, inf and non-numbers first.
_RULES: dict[str, tuple[Any, str]] = {
    "finite": (lambda v: True, "a finite number"),
    ">=0": (lambda v: v >= 0, "a finite number >= 0"),
    ">0": (lambda v: v > 0, "a finite number > 0"),
    ">=1": (lambda v: v >= 1, "a number >= 1"),
    "[0,1]": (lambda v: 0 <= v <= 1, "a number in [0, 1]"),
    "[0,1)": (lambda v: 0 <= v < 1, "a number in [0, 1)"),
    "(0,1)": (lambda v: 0 < v < 1, "a number in (0, 1)"),
}


def check_fields(obj: object, prefix: str = "", **rules: str) -> None:
    """Check a config's numeric fields, each against a named rule of `_RULES` (a trailing "?" lets None
    through), so that every flag is refused at parse time with its name, value and range, before anything
    moves."""
    for name, rule in rules.items():
        value = getattr(obj, name)
        optional = rule.endswith("?")
        if value is None and optional:
            continue
        test, wording = _RULES[rule.rstrip("?")]
        number = isinstance(value, int | float) and not isinstance(value, bool)
        require(number and math.isfinite(value) and test(value), prefix + name, value,
                wording + (" (or None)" if optional else ""))


def check_finite(name: str, values: Any) -> None:
    """Raise naming `name` when a float array holds NaN or inf (integer and bool arrays always pass)."""
    arr = np.asarray(values)
    if arr.dtype.kind in "fc":
        bad = ~np.isfinite(arr)
        if bad.any():
            raise ValueError(f"{name} holds {int(bad.sum())} non-finite values (NaN or inf) of {arr.size}; "
                             "non-finite data never enters a buffer (it would turn every weight into NaN)")


def check_finite_mapping(prefix: str, arrays: Mapping[str, Any]) -> None:
    for key, value in arrays.items():
        check_finite(f"{prefix}[{key!r}]", value)


def check_losses(info: Mapping[str, Any], step: int) -> None:
    """Stop training on a non-finite loss, before an optimiser step or a checkpoint can keep it."""
    for key, value in info.items():
        if "loss" in key and not math.isfinite(float(value)):
            raise FloatingPointError(
                f"{key}={value} at update {step}: training stopped before anything was saved (the last "
                "checkpoint "
                "holds finite weights). Check the prior datasets and rewards for extreme values, or lower "
                "the "
                "learning rates (learner.* / the policy's actor_lr, critic_lr)"
            )


def check_robot_fields(robot: object, prefix: str = "robot.") -> None:
    """The robot config's numbers its own `__post_init__` leaves to the caller (the sim twin's seed: numpy
    refuses a negative one only when the robot connects)."""
    if hasattr(robot, "seed"):
        check_fields(robot, prefix, seed=">=0?")
