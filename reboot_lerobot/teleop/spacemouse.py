"""SpaceMouse teleoperator: a 3Dconnexion 3D mouse over hidapi, mapped to the hand's 19-D reset action.

The cap moves the wrist end-effector target (the orientation is fixed by the setup, so rotation is read but
not used); one button toggles the fingers between an open pose and a power grasp. `get_teleop_events()`
follows LeRobot's gamepad teleoperator so recorders and HIL loops read both the same way.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
from lerobot.teleoperators.teleoperator import Teleoperator
from lerobot.teleoperators.utils import TeleopEvents
from lerobot.utils.errors import DeviceNotConnectedError

from reboot_lerobot.hand.features import ACTION_KEYS, WRIST_KEYS, action_dict
from reboot_lerobot.teleop import poses
from reboot_lerobot.teleop.config_spacemouse import SpaceMouseConfig, parse_axis_map
from reboot_lerobot.teleop.hid_reports import (
    VENDOR_IDS,
    SpaceMouseState,
    is_spacemouse,
    model_name,
    parse_report,
)

logger = logging.getLogger(__name__)

STOP_RECORDING = "stop_recording"  # extra event key: end the whole recording session


class SpaceMouseNotFoundError(ConnectionError):
    """No 3Dconnexion device could be opened."""


class SpaceMouseDisconnectedError(DeviceNotConnectedError):
    """The device stopped answering (unplugged, receiver out of range) while in use."""


def _hid():
    try:
        import hid
    except ImportError as e:  # pragma: no cover - hidapi is a dependency of the plugin
        raise ImportError("the SpaceMouse needs hidapi: pip install 'hidapi>=0.14'") from e
    return hid


class SpaceMouse(Teleoperator):
    config_class = SpaceMouseConfig
    name = "reboot_spacemouse"

    def __init__(self, config: SpaceMouseConfig):
        super().__init__(config)
        self.config = config
        self._axis_map = parse_axis_map(config.axis_map)
        self._device = None
        self.device_info: dict | None = None
        self.state = SpaceMouseState()
        self._open = np.asarray(config.open_pose, float) if config.open_pose else poses.open_pose()
        self._grasp = np.asarray(config.grasp_pose, float) if config.grasp_pose else poses.grasp_pose()
        bounds = poses.wrist_bounds()
        self._lower = (
            np.asarray(config.wrist_lower, float) if config.wrist_lower else (bounds[0] if bounds else None)
        )
        self._upper = (
            np.asarray(config.wrist_upper, float) if config.wrist_upper else (bounds[1] if bounds else None)
        )
        self.reset_episode()

    # ---- LeRobot Teleoperator API -------------------------------------------------------------------------
    @property
    def action_features(self) -> dict:
        return {k: float for k in ACTION_KEYS}

    @property
    def feedback_features(self) -> dict:
        return {k: float for k in WRIST_KEYS}

    @property
    def is_connected(self) -> bool:
        return self._device is not None

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        """The device reports zero at rest; the dead zone absorbs drift, so there is nothing to calibrate."""

    def configure(self) -> None:
        """No device-side settings are needed."""

    def connect(self, calibrate: bool = True) -> None:
        hid = _hid()
        info = self._find_device(hid)
        dev = hid.device()
        try:
            dev.open_path(info["path"])
            dev.set_nonblocking(1)
        except (OSError, ValueError) as e:
            raise SpaceMouseNotFoundError(
                f"found {model_name(info)} at {info['path']!r} but could not open it ({e}). On Linux give "
                "your "
                'user access to hidraw, e.g. a udev rule: KERNEL=="hidraw*", ATTRS{idVendor}=="256f", '
                'MODE="0666" (046d for older models), then re-plug the device; or close 3DxWare/spacenavd, '
                "which hold the device exclusively."
            ) from e
        self._device, self.device_info = dev, info
        logger.info("connected to %s (%s)", model_name(info), info.get("path"))

    def disconnect(self) -> None:
        if self._device is not None:
            try:
                self._device.close()
            finally:
                self._device = None

    def send_feedback(self, feedback: dict[str, Any]) -> None:
        """Give the robot's current wrist position; the next target is this position + the cap's delta."""
        missing = [k for k in WRIST_KEYS if k not in feedback]
        if missing:
            raise KeyError(f"SpaceMouse feedback needs {list(WRIST_KEYS)}; missing {missing}")
        self._wrist_ref = np.array([float(feedback[k]) for k in WRIST_KEYS])

    def get_action(self) -> dict[str, float]:
        if not self.is_connected:
            raise DeviceNotConnectedError("SpaceMouse is not connected. Run `.connect()` first.")
        self._poll()
        target = self._wrist_ref + self.wrist_delta()
        if self._lower is not None and self._upper is not None:
            target = np.clip(target, self._lower, self._upper)
        self._wrist_ref = target
        fingers = self._grasp if self.fingers_closed else self._open
        return action_dict(np.concatenate([fingers, target]))

    def get_teleop_events(self) -> dict[Any, bool]:
        """Events since the last call (latched, so a click between two reads is not lost)."""
        if self.is_connected:
            self._poll()
        ev = self._events
        self._events = self._empty_events()
        held = self._held_mask() != 0 or bool(np.any(self.wrist_delta()))
        ev[TeleopEvents.IS_INTERVENTION] = held
        ev[TeleopEvents.TERMINATE_EPISODE] = ev[TeleopEvents.RERECORD_EPISODE] or ev[STOP_RECORDING]
        return ev

    # ---- mapping ------------------------------------------------------------------------------------------
    def reset_episode(self, wrist: np.ndarray | None = None) -> None:
        """Start a new episode: fingers open, wrist target at `wrist` (or the configured start)."""
        start = (
            wrist
            if wrist is not None
            else (
                np.asarray(self.config.initial_wrist, float)
                if self.config.initial_wrist
                else poses.wrist_start()
            )
        )
        self._wrist_ref = np.asarray(start, dtype=float).copy()
        self.fingers_closed = False
        self._events = self._empty_events()
        self._press_t: dict[int, float] = {}
        self._chord = False
        self._prev_buttons = self.state.buttons

    def normalized(self, axis: str) -> float:
        v = float(np.clip(self.state.axes[axis] / self.config.full_scale, -1.0, 1.0))
        dz = self.config.deadzone
        return 0.0 if abs(v) < dz else float(np.sign(v) * (abs(v) - dz) / (1.0 - dz))

    def wrist_delta(self) -> np.ndarray:
        """Robot-frame wrist displacement (m) for this control step."""
        return np.array([s * self.normalized(a) for a, s in self._axis_map]) * self.config.max_step_m

    # ---- device I/O ---------------------------------------------------------------------------------------
    def _find_device(self, hid) -> dict:
        try:
            infos = list(hid.enumerate())
        except OSError as e:
            raise SpaceMouseNotFoundError(
                f"could not list HID devices ({e}); is hidapi able to see /dev/hidraw*?"
            ) from e
        cfg = self.config
        cands = [i for i in infos if is_spacemouse(i)]
        if cfg.path is not None:
            want = cfg.path.encode() if isinstance(cfg.path, str) else cfg.path
            cands = [i for i in infos if i.get("path") in (want, cfg.path)]
        if cfg.vendor_id is not None:
            cands = [i for i in cands if int(i.get("vendor_id", -1)) == cfg.vendor_id]
        if cfg.product_id is not None:
            cands = [i for i in cands if int(i.get("product_id", -1)) == cfg.product_id]
        # Multi-interface receivers list several entries; the multi-axis controller is usage page 1, usage 8.
        cands.sort(key=lambda i: (int(i.get("usage_page", 1)), int(i.get("usage", 8))) != (1, 8))
        if not cands:
            seen = ", ".join(
                f"{int(i.get('vendor_id', 0)):04x}:{int(i.get('product_id', 0)):04x}" for i in infos
            )
            raise SpaceMouseNotFoundError(
                "no SpaceMouse found: check that the 3D mouse (or its wireless receiver) is plugged in and "
                "switched "
                f"on, that `lsusb` lists vendor {' or '.join(f'{v:04x}' for v in VENDOR_IDS)}, and that your "
                "user "
                "can read /dev/hidraw* (udev rule); filters: "
                f"vendor_id={cfg.vendor_id}, product_id={cfg.product_id}, path={cfg.path}. HID devices seen: "
                f"[{seen or 'none'}]"
            )
        return cands[0]

    def _poll(self) -> None:
        """Drain the pending reports, updating axes and buttons in arrival order."""
        for _ in range(self.config.max_reads_per_step):
            try:
                data = self._device.read(64)
            except (OSError, ValueError) as e:
                name = model_name(self.device_info or {})
                self.disconnect()
                raise SpaceMouseDisconnectedError(
                    f"lost the SpaceMouse ({name}) mid-episode: {e}. Check the cable / receiver and "
                    "batteries, "
                    "then reconnect; the partial episode is not kept."
                ) from e
            if not data:
                return
            if parse_report(data, self.state) and self.state.buttons != self._prev_buttons:
                self._on_buttons(self.state.buttons)

    def _held_mask(self) -> int:
        return self.state.buttons

    def _on_buttons(self, mask: int) -> None:
        cfg, now = self.config, time.monotonic()
        prev, self._prev_buttons = self._prev_buttons, mask
        pressed, released = mask & ~prev, prev & ~mask
        g, s = 1 << cfg.grasp_button, 1 << cfg.success_button
        if mask & g and mask & s:
            self._chord = True
        for bit in range(mask.bit_length() + prev.bit_length() + 1):
            b = 1 << bit
            if pressed & b:
                self._press_t[bit] = now
                if cfg.rerecord_button == bit:
                    self._events[TeleopEvents.RERECORD_EPISODE] = True
                elif cfg.stop_button == bit:
                    self._events[STOP_RECORDING] = True
            if released & b:
                held_s = now - self._press_t.pop(bit, now)
                if bit in (cfg.grasp_button, cfg.success_button) and self._chord:
                    if not mask & (g | s):  # both released: one re-record per chord
                        self._chord = False
                        if cfg.rerecord_button is None:
                            self._events[TeleopEvents.RERECORD_EPISODE] = True
                elif bit == cfg.grasp_button:
                    self.fingers_closed = not self.fingers_closed
                elif bit == cfg.success_button:
                    if cfg.stop_button is None and held_s >= cfg.stop_hold_s:
                        self._events[STOP_RECORDING] = True
                    else:
                        self._events[TeleopEvents.SUCCESS] = True

    @staticmethod
    def _empty_events() -> dict[Any, bool]:
        return {
            TeleopEvents.IS_INTERVENTION: False,
            TeleopEvents.TERMINATE_EPISODE: False,
            TeleopEvents.SUCCESS: False,
            TeleopEvents.RERECORD_EPISODE: False,
            TeleopEvents.FAILURE: False,
            STOP_RECORDING: False,
        }
