"""Action checks shared by the real hand and its sim twin, so both refuse and clip the same way.

NaN/inf targets are refused before anything is sent (a policy that diverged must not move the hand);
targets outside the joint limits or the wrist workspace are clipped, logged once per call, and the clipped
values are what `send_action` returns (LeRobot's convention: return the action actually sent).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from .features import ACTION_KEYS, JOINT_KEYS, WRIST_KEYS

logger = logging.getLogger(__name__)


class UnsafeActionError(ValueError):
    """An action that must not be sent at all (non-finite values, unknown keys, a partial wrist target)."""


@dataclass
class CheckedAction:
    """The validated action split into joint and wrist targets, plus what clipping changed."""

    joints: dict[str, float]  # "<joint>.pos" -> radians, only the joints present in the action
    wrist: dict[str, float] | None  # "wrist.x/y/z" -> metres, or None when the action has no wrist target
    clipped: dict[str, tuple[float, float]] = field(default_factory=dict)  # key -> (asked, sent)

    def sent(self) -> dict[str, float]:
        return {**self.joints, **(self.wrist or {})}


def check_action(
    action: Mapping[str, float],
    joint_lower: Sequence[float],
    joint_upper: Sequence[float],
    wrist_lower: Sequence[float],
    wrist_upper: Sequence[float],
    who: str = "hand",
) -> CheckedAction:
    """Validate an action dict against the hand's features and clip it to the given limits.

    Limits are in `JOINT_KEYS` / `WRIST_KEYS` order. A subset of the joints may be given (only those are
    commanded); the wrist is either fully given (x, y, z) or absent.
    """
    unknown = sorted(set(action) - set(ACTION_KEYS))
    if unknown:
        raise UnsafeActionError(f"{who}: unknown action keys {unknown}; expected some of {list(ACTION_KEYS)}")
    values: dict[str, float] = {}
    bad = []
    for k, v in action.items():
        try:
            f = float(v)
        except (TypeError, ValueError) as e:
            raise UnsafeActionError(f"{who}: action '{k}' = {v!r} is not a number") from e
        if not math.isfinite(f):
            bad.append(f"{k}={f}")
        values[k] = f
    if bad:
        raise UnsafeActionError(f"{who}: refusing a non-finite action ({', '.join(bad)}); nothing was sent. "
                                f"Check the policy output (a diverged network or a missing normalisation).")
    wrist_given = [k for k in WRIST_KEYS if k in values]
    if wrist_given and len(wrist_given) != len(WRIST_KEYS):
        raise UnsafeActionError(
            f"{who}: the wrist target needs all of {list(WRIST_KEYS)}, got only {wrist_given}"
        )

    out = CheckedAction(joints={}, wrist=None)
    for k, lo, hi in zip(JOINT_KEYS, joint_lower, joint_upper, strict=True):
        if k in values:
            out.joints[k] = _clip(k, values[k], lo, hi, out.clipped)
    if wrist_given:
        out.wrist = {k: _clip(k, values[k], lo, hi, out.clipped)
                     for k, lo, hi in zip(WRIST_KEYS, wrist_lower, wrist_upper, strict=True)}
    if out.clipped:
        logger.warning("%s: clipped %d target(s) to the limits: %s", who, len(out.clipped),
                       ", ".join(f"{k} {a:.4f}->{s:.4f}" for k, (a, s) in out.clipped.items()))
    return out


def _clip(key: str, value: float, lo: float, hi: float, clipped: dict[str, tuple[float, float]]) -> float:
    sent = min(float(hi), max(float(lo), value))
    if sent != value:
        clipped[key] = (value, sent)
    return sent
