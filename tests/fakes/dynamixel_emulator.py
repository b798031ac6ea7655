"""A chain of X-series Dynamixel motors emulated behind a serial port, byte for byte.

It answers Protocol 2.0 PING, READ, WRITE, SYNC_READ and SYNC_WRITE from a per-motor control table, so that
`lerobot.motors.dynamixel.DynamixelMotorsBus` and the real `dynamixel_sdk` packet code run unchanged against
it: the SDK builds and parses every byte, this module checks them with its own CRC and framing
(`protocol2`). That is how the hand is tested without hardware (the way LeRobot tests its buses), and it can
also dry-run a hand script on a desk. Motors track their goal instantly when torque is on, refuse EEPROM
writes while torque is on (like real ones), and `silent = True` makes the whole chain stop answering, like a
bus whose power or USB link was lost.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass, field

import dynamixel_sdk

from reboot_lerobot.hand import protocol2 as p2

# Addresses of the X-series control table (e-Manual; the same as lerobot.motors.dynamixel.tables).
MODEL_NUMBER = 0
FIRMWARE = 6
ID = 7
BAUD_RATE = 8
RETURN_DELAY = 9
DRIVE_MODE = 10
OPERATING_MODE = 11
HOMING_OFFSET = 20
MAX_POSITION = 48
MIN_POSITION = 52
TORQUE_ENABLE = 64
STATUS_RETURN_LEVEL = 68
BUS_WATCHDOG = 98
GOAL_POSITION = 116
PRESENT_POSITION = 132
TABLE_SIZE = 147
EEPROM_END = 64  # addresses below this are EEPROM: writable only with torque off
READ_ONLY = [(0, 7), (120, 147)]  # model/firmware, realtime tick .. present temperature

MODEL_NUMBERS = {"xm430-w350": 1020, "xc330-t288": 1220, "xc330-t181": 1210, "xl330-m288": 1200,
                 "xl430-w250": 1060, "xm540-w270": 1120, "xh540-w150": 1110, "xc430-w150": 1070,
                 "xl330-m077": 1190}


@dataclass
class EmulatedMotor:
    """One motor: a control table plus the shaft's true encoder position (0..4095 per turn)."""

    dxl_id: int
    model_number: int
    actual: int = 2048
    table: bytearray = field(default_factory=lambda: bytearray(TABLE_SIZE))

    def __post_init__(self) -> None:
        self.table[MODEL_NUMBER:MODEL_NUMBER + 2] = p2.le_bytes(self.model_number, 2)
        self.table[FIRMWARE] = 52
        self.table[ID] = self.dxl_id
        self.table[BAUD_RATE] = 3  # 1 Mbps
        self.table[RETURN_DELAY] = 250
        self.table[OPERATING_MODE] = 3  # position control
        self.table[MAX_POSITION:MAX_POSITION + 4] = p2.le_bytes(4095, 4)
        self.table[STATUS_RETURN_LEVEL] = 2
        self._refresh_present()

    def reg(self, addr: int, length: int, signed: bool = False) -> int:
        return p2.from_le(bytes(self.table[addr:addr + length]), signed=signed)

    @property
    def torque_on(self) -> bool:
        return bool(self.table[TORQUE_ENABLE])

    @property
    def present(self) -> int:
        return self.reg(PRESENT_POSITION, 4, signed=True)

    @property
    def goal(self) -> int:
        return self.reg(GOAL_POSITION, 4, signed=True)

    def _sign(self) -> int:
        return -1 if self.table[DRIVE_MODE] & 0x01 else 1

    def _refresh_present(self) -> None:
        # X-series: Present_Position = Actual_Position + Homing_Offset (direction reversed by Drive_Mode bit
        # 0).
        present = self._sign() * self.actual + self.reg(HOMING_OFFSET, 4, signed=True)
        self.table[PRESENT_POSITION:PRESENT_POSITION + 4] = p2.le_bytes(present, 4)

    def move_by_hand(self, actual: int) -> None:
        """Back-drive the shaft (only possible with torque off, as with a real motor)."""
        if not self.torque_on:
            self.actual = int(actual)
        self._refresh_present()

    def write(self, addr: int, data: bytes) -> int:
        """Apply a register write; returns the status error code the motor would answer."""
        end = addr + len(data)
        if end > TABLE_SIZE or addr < 0:
            return p2.ERR_ACCESS
        if any(addr < hi and end > lo for lo, hi in READ_ONLY):
            return p2.ERR_ACCESS
        if addr < EEPROM_END and self.torque_on:
            return p2.ERR_ACCESS
        if addr <= GOAL_POSITION < end:
            goal = p2.from_le(bytes(data[GOAL_POSITION - addr:GOAL_POSITION - addr + 4]), signed=True)
            lo, hi = self.reg(MIN_POSITION, 4, signed=True), self.reg(MAX_POSITION, 4, signed=True)
            if self.table[OPERATING_MODE] == 3 and not lo <= goal <= hi:
                return p2.ERR_DATA_LIMIT
        self.table[addr:end] = data
        if self.torque_on:  # ideal position servo: the shaft reaches the goal at once
            self.actual = self._sign() * (self.goal - self.reg(HOMING_OFFSET, 4, signed=True))
        self._refresh_present()
        return p2.ERR_NONE

    def read(self, addr: int, length: int) -> tuple[int, bytes]:
        if addr < 0 or addr + length > TABLE_SIZE:
            return p2.ERR_ACCESS, b""
        self._refresh_present()
        return p2.ERR_NONE, bytes(self.table[addr:addr + length])


class EmulatedChain:
    """Motors daisy-chained on one bus; `handle()` turns one instruction packet into the status replies."""

    def __init__(self, ids: list[int], model: str = "xm430-w350") -> None:
        if model not in MODEL_NUMBERS:
            raise ValueError(f"unknown model '{model}'; known: {sorted(MODEL_NUMBERS)}")
        self.motors = {i: EmulatedMotor(i, MODEL_NUMBERS[model]) for i in ids}
        self.silent = False
        self.received: list[p2.Packet] = []  # instructions the motors got (not those sent while silent)
        self.wire: list[bytes] = []  # every frame the host put on the wire

    def handle(self, frame: bytes) -> bytes:
        self.wire.append(frame)
        if self.silent:
            return b""
        try:
            pkt = p2.parse_packet(frame)
        except p2.PacketError:
            return b""  # real motors ignore corrupt frames
        self.received.append(pkt)
        targets = list(self.motors) if pkt.dxl_id == p2.BROADCAST_ID else [pkt.dxl_id]
        targets = [t for t in targets if t in self.motors]
        inst, prm = pkt.instruction, pkt.params
        if inst == p2.PING:
            return b"".join(
                p2.build_status(t, params=p2.le_bytes(self.motors[t].model_number, 2) + bytes([52]))
                for t in targets
            )
        if inst == p2.READ and pkt.dxl_id != p2.BROADCAST_ID and targets:
            err, data = self.motors[targets[0]].read(p2.from_le(prm[0:2]), p2.from_le(prm[2:4]))
            return p2.build_status(targets[0], err, data)
        if inst == p2.WRITE and pkt.dxl_id != p2.BROADCAST_ID and targets:
            err = self.motors[targets[0]].write(p2.from_le(prm[0:2]), prm[2:])
            return p2.build_status(targets[0], err)
        if inst == p2.SYNC_READ:
            addr, length = p2.from_le(prm[0:2]), p2.from_le(prm[2:4])
            out = b""
            for t in prm[4:]:
                if t in self.motors:
                    err, data = self.motors[t].read(addr, length)
                    out += p2.build_status(t, err, data)
            return out
        if inst == p2.SYNC_WRITE:
            addr, length = p2.from_le(prm[0:2]), p2.from_le(prm[2:4])
            block = prm[4:]
            for k in range(0, len(block), 1 + length):
                t = block[k]
                if t in self.motors:
                    self.motors[t].write(addr, block[k + 1:k + 1 + length])
            return b""  # sync write has no status replies
        if pkt.dxl_id != p2.BROADCAST_ID and targets:
            return p2.build_status(targets[0], p2.ERR_INSTRUCTION)
        return b""

    def writes_to(self, addr: int) -> list[p2.Packet]:
        """Instruction packets (WRITE or SYNC_WRITE) the motors received for a register."""
        return [
            p for p in self.received
            if p.instruction in (p2.WRITE, p2.SYNC_WRITE) and p2.from_le(p.params[0:2]) == addr
        ]


class EmulatedSerial:
    """The slice of `serial.Serial` that `dynamixel_sdk.PortHandler` uses, wired to an `EmulatedChain`."""

    def __init__(self, chain: EmulatedChain) -> None:
        self.chain = chain
        self._tx = bytearray()
        self._rx = bytearray()
        self.is_open = True

    @property
    def in_waiting(self) -> int:
        return len(self._rx)

    def reset_input_buffer(self) -> None:
        self._rx.clear()

    def flush(self) -> None:
        """Wait until written bytes have left (dynamixel-sdk 3.8's `clearPort`); the chain answers at once."""

    def write(self, data: bytes | list[int]) -> int:
        data = bytes(data)
        self._tx.extend(data)
        for frame in p2.split_stream(self._tx):
            self._rx.extend(self.chain.handle(frame))
        return len(data)

    def read(self, size: int = 1) -> bytes:
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    def close(self) -> None:
        self.is_open = False


_CHAINS: dict[str, EmulatedChain] = {}


class EmulatedPortHandler(dynamixel_sdk.PortHandler):
    """`dynamixel_sdk.PortHandler` whose serial device is an emulated chain registered for its port name."""

    def setupPort(self, cflag_baud: int) -> bool:  # noqa: N802  (SDK method name)
        if self.port_name not in _CHAINS:
            return False
        if self.is_open:
            self.closePort()
        self.ser = EmulatedSerial(_CHAINS[self.port_name])
        self.is_open = True
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        return True


@contextlib.contextmanager
def emulated_port(port: str, chain: EmulatedChain) -> Iterator[EmulatedChain]:
    """Make every `DynamixelMotorsBus` created inside the block talk to `chain` when it opens `port`."""
    _CHAINS[port] = chain
    original = dynamixel_sdk.PortHandler
    dynamixel_sdk.PortHandler = EmulatedPortHandler
    try:
        yield chain
    finally:
        dynamixel_sdk.PortHandler = original
        _CHAINS.pop(port, None)
