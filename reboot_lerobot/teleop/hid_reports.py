"""3Dconnexion HID device table and report parsing, kept free of I/O so it can be tested byte by byte.

The devices speak a small fixed protocol: report 1 carries translation (x, y, z as int16 little-endian; newer
wireless models append rotation in the same 13-byte report), report 2 rotation (rx, ry, rz), report 3 a button
bitmask. Raw axis values span about +/-350 on current models (older SpaceNavigators reach ~+/-512, so values
are clipped after scaling).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

VENDOR_LOGITECH = 0x046D  # early devices were made by Logitech and carry its vendor id
VENDOR_3DCONNEXION = 0x256F

# (vendor id, product id) -> model name, for the common models.
KNOWN_DEVICES: dict[tuple[int, int], str] = {
    (VENDOR_LOGITECH, 0xC623): "SpaceTraveler",
    (VENDOR_LOGITECH, 0xC625): "SpacePilot",
    (VENDOR_LOGITECH, 0xC626): "SpaceNavigator",
    (VENDOR_LOGITECH, 0xC627): "SpaceExplorer",
    (VENDOR_LOGITECH, 0xC628): "SpaceNavigator for Notebooks",
    (VENDOR_LOGITECH, 0xC629): "SpacePilot Pro",
    (VENDOR_LOGITECH, 0xC62B): "SpaceMouse Pro",
    (VENDOR_3DCONNEXION, 0xC62E): "SpaceMouse Wireless (cable)",
    (VENDOR_3DCONNEXION, 0xC62F): "SpaceMouse Wireless (receiver)",
    (VENDOR_3DCONNEXION, 0xC631): "SpaceMouse Pro Wireless (cable)",
    (VENDOR_3DCONNEXION, 0xC632): "SpaceMouse Pro Wireless (receiver)",
    (VENDOR_3DCONNEXION, 0xC633): "SpaceMouse Enterprise",
    (VENDOR_3DCONNEXION, 0xC635): "SpaceMouse Compact",
    (VENDOR_3DCONNEXION, 0xC636): "SpaceMouse Module",
    (VENDOR_3DCONNEXION, 0xC652): "3Dconnexion Universal Receiver",
}
VENDOR_IDS = (VENDOR_LOGITECH, VENDOR_3DCONNEXION)

REPORT_TRANSLATION = 1
REPORT_ROTATION = 2
REPORT_BUTTONS = 3
AXES = ("x", "y", "z", "rx", "ry", "rz")


@dataclass
class SpaceMouseState:
    """Latest raw axis values (device frame, int16 counts) and the held buttons as a bitmask."""

    axes: dict[str, int] = field(default_factory=lambda: dict.fromkeys(AXES, 0))
    buttons: int = 0

    def button(self, index: int) -> bool:
        return bool(self.buttons >> index & 1)


def is_spacemouse(info: dict) -> bool:
    """A hid.enumerate() entry that is a 3Dconnexion device (known product, or any product of its vendor
    id)."""
    vid, pid = int(info.get("vendor_id", 0)), int(info.get("product_id", 0))
    if (vid, pid) in KNOWN_DEVICES:
        return True
    return vid == VENDOR_3DCONNEXION or (
        vid == VENDOR_LOGITECH
        and 0xC600 <= pid <= 0xC6FF
        and "3dconnexion" in str(info.get("manufacturer_string", "")).lower()
    )


def model_name(info: dict) -> str:
    key = (int(info.get("vendor_id", 0)), int(info.get("product_id", 0)))
    return KNOWN_DEVICES.get(key, str(info.get("product_string") or f"3Dconnexion {key[0]:04x}:{key[1]:04x}"))


def _int16s(payload: bytes, n: int) -> tuple[int, ...]:
    return struct.unpack(f"<{n}h", payload[: 2 * n])


def parse_report(data: bytes | list[int], state: SpaceMouseState) -> bool:
    """Update `state` from one HID input report; returns False for reports it does not know (LEDs,
    battery)."""
    raw = bytes(data)
    if not raw:
        return False
    report_id, payload = raw[0], raw[1:]
    if report_id == REPORT_TRANSLATION and len(payload) >= 6:
        state.axes.update(zip(("x", "y", "z"), _int16s(payload, 3)))
        if len(payload) >= 12:  # newer models: translation and rotation in one 13-byte report
            state.axes.update(zip(("rx", "ry", "rz"), _int16s(payload[6:], 3)))
        return True
    if report_id == REPORT_ROTATION and len(payload) >= 6:
        state.axes.update(zip(("rx", "ry", "rz"), _int16s(payload, 3)))
        return True
    if report_id == REPORT_BUTTONS and len(payload) >= 1:
        state.buttons = int.from_bytes(payload, "little")
        return True
    return False


def encode_translation(x: int, y: int, z: int, rotation: tuple[int, int, int] | None = None) -> bytes:
    """The bytes a device sends for a translation (optionally combined with rotation, as newer models do)."""
    vals = (x, y, z) + (tuple(rotation) if rotation is not None else ())
    return bytes([REPORT_TRANSLATION]) + struct.pack(f"<{len(vals)}h", *vals)


def encode_rotation(rx: int, ry: int, rz: int) -> bytes:
    return bytes([REPORT_ROTATION]) + struct.pack("<3h", rx, ry, rz)


def encode_buttons(mask: int, n_bytes: int = 2) -> bytes:
    return bytes([REPORT_BUTTONS]) + int(mask).to_bytes(n_bytes, "little")
