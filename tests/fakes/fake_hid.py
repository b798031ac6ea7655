"""A stand-in for the `hid` module that replays byte-level reports, for tests and dry runs without a device.

It mimics cython-hidapi: `enumerate()` lists the plugged devices, `device()` opens one by path, `read()`
returns queued reports one at a time (an empty list when none is pending) and raises OSError once unplugged,
as hidapi does when the hidraw node disappears.
"""

from __future__ import annotations

import sys
from collections import deque
from contextlib import contextmanager

from reboot_lerobot.teleop.hid_reports import VENDOR_3DCONNEXION, model_name


class FakeHid:
    def __init__(self, vendor_id: int = VENDOR_3DCONNEXION, product_id: int = 0xC635, plugged: bool = True):
        self.info = {"vendor_id": vendor_id, "product_id": product_id, "path": b"/dev/hidraw-fake0",
                     "usage_page": 1, "usage": 8, "interface_number": 0, "manufacturer_string": "3Dconnexion"}
        self.info["product_string"] = model_name(self.info)
        self.plugged = plugged
        self.reports: deque[bytes] = deque()
        self.opened = 0

    # test controls
    def push(self, *reports: bytes) -> None:
        self.reports.extend(bytes(r) for r in reports)

    def unplug(self) -> None:
        self.plugged = False

    # the hid module API
    def enumerate(self, vendor_id: int = 0, product_id: int = 0) -> list[dict]:
        return [dict(self.info)] if self.plugged else []

    def device(self) -> _FakeDevice:
        return _FakeDevice(self)

    @contextmanager
    def installed(self):
        """Make `import hid` return this fake for the duration (stock lerobot tools import it themselves)."""
        old = sys.modules.get("hid")
        sys.modules["hid"] = self  # type: ignore[assignment]
        try:
            yield self
        finally:
            if old is None:
                sys.modules.pop("hid", None)
            else:
                sys.modules["hid"] = old


class _FakeDevice:
    def __init__(self, bus: FakeHid):
        self._bus, self._open = bus, False

    def open_path(self, path: bytes) -> None:
        if not self._bus.plugged or path != self._bus.info["path"]:
            raise OSError("open failed")
        self._open = True
        self._bus.opened += 1

    def set_nonblocking(self, flag: int) -> int:
        return 0

    def read(self, max_length: int, timeout_ms: int = 0) -> list[int]:
        if not self._open:
            raise ValueError("not open")
        if not self._bus.plugged:
            raise OSError("read error")
        return list(self._bus.reports.popleft()[:max_length]) if self._bus.reports else []

    def get_product_string(self) -> str:
        return self._bus.info["product_string"]

    def get_manufacturer_string(self) -> str:
        return self._bus.info["manufacturer_string"]

    def close(self) -> None:
        self._open = False
