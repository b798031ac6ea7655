"""Draccus config of the SpaceMouse teleoperator (`--teleop.type=reboot_spacemouse`)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.teleoperators.config import TeleoperatorConfig

from reboot_lerobot.checks import check_fields


@TeleoperatorConfig.register_subclass("reboot_spacemouse")
@dataclass
class SpaceMouseConfig(TeleoperatorConfig):
    """How the 3D mouse maps onto the hand's reset action (wrist xyz target + open/closed fingers).

    The paper teleoperates resets with "a 3D mouse and a discrete finger closing command": the cap moves the
    wrist, one button toggles the fingers between an open pose and a power grasp.
    """

    # Pick a device; None = the first 3Dconnexion device found. `path` (from hid.enumerate) wins over ids.
    vendor_id: int | None = None
    product_id: int | None = None
    path: str | None = None
    # Raw counts at full deflection; values are divided by this, dead-zoned, then clipped to [-1, 1].
    full_scale: float = 350.0
    deadzone: float = 0.1
    # Wrist displacement (m) per control step at full deflection: 0.01 m at 10 Hz = 10 cm/s.
    max_step_m: float = 0.01
    # Robot axis <- device axis with sign. Device (HID) frame: +x right, +y toward the operator, +z pressing
    # down. Default: the operator stands behind the hand facing the wall, so pushing the cap away moves the
    # wrist to the wall (+x), left moves it left (+y), lifting raises it (+z).
    axis_map: str = "-y,-x,-z"
    # Button bits (0 = left/first button). rerecord/stop None: chord of both buttons = re-record,
    # holding the success button >= stop_hold_s = stop recording (two-button models have no more buttons).
    grasp_button: int = 0
    success_button: int = 1
    rerecord_button: int | None = None
    stop_button: int | None = None
    stop_hold_s: float = 1.5
    # Finger poses (16 joint targets, rad, FINGER_JOINTS order); None = the hand's defaults (teleop/poses.py).
    open_pose: list[float] | None = None
    grasp_pose: list[float] | None = None
    # Wrist target before the robot reports its wrist (send_feedback); None = the hand's table-start pose.
    initial_wrist: list[float] | None = None
    # Workspace clip for the wrist target; None = the hand's workspace (sim constants).
    wrist_lower: list[float] | None = None
    wrist_upper: list[float] | None = None
    # Reports drained per get_action (the device sends ~60-125 reports/s; a 10 Hz loop reads about 12).
    max_reads_per_step: int = 256

    def __post_init__(self) -> None:
        parse_axis_map(self.axis_map)  # fail at parse time, naming the field
        check_fields(self, "teleop.", vendor_id=">=0?", product_id=">=0?", full_scale=">0", deadzone="[0,1)",
                     max_step_m=">0", grasp_button=">=0", success_button=">=0", rerecord_button=">=0?",
                     stop_button=">=0?", stop_hold_s=">0", max_reads_per_step=">=1")
        if not 0.0 <= self.deadzone < 1.0:
            raise ValueError(f"spacemouse.deadzone={self.deadzone} must be in [0, 1)")
        if self.full_scale <= 0 or self.max_step_m <= 0:
            raise ValueError("spacemouse.full_scale and spacemouse.max_step_m must be > 0")
        for name in ("open_pose", "grasp_pose"):
            pose = getattr(self, name)
            if pose is not None and len(pose) != 16:
                raise ValueError(f"spacemouse.{name} has {len(pose)} values; give 16 joint targets (rad)")
        for name in ("initial_wrist", "wrist_lower", "wrist_upper"):
            v = getattr(self, name)
            if v is not None and len(v) != 3:
                raise ValueError(f"spacemouse.{name} has {len(v)} values; give x, y, z in metres")
        if self.grasp_button == self.success_button:
            raise ValueError("spacemouse.grasp_button and spacemouse.success_button must differ")


def parse_axis_map(spec: str) -> list[tuple[str, float]]:
    """'-y,-x,-z' -> [('y', -1.0), ('x', -1.0), ('z', -1.0)] for robot x, y, z."""
    parts = [p.strip() for p in spec.split(",")]
    out = []
    for p in parts:
        sign = -1.0 if p.startswith("-") else 1.0
        axis = p.lstrip("+-")
        if axis not in ("x", "y", "z", "rx", "ry", "rz"):
            raise ValueError(f"spacemouse.axis_map={spec!r}: {p!r} is not a device axis (x, y, z, rx, ry, rz "
                             "with an optional sign), e.g. '-y,-x,-z'")
        out.append((axis, sign))
    if len(out) != 3:
        raise ValueError(f"spacemouse.axis_map={spec!r} needs three comma-separated entries (robot x, y, z)")
    return out
