"""Dynamixel Protocol 2.0 framing: CRC-16, byte stuffing, instruction and status packets.

Written from the ROBOTIS e-Manual (Protocol 2.0) rather than taken from `dynamixel_sdk`, so that the bus
emulator used in the tests checks the SDK's bytes against an independent implementation instead of against
itself.

Packet layout: ``FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAMS... | CRC_L CRC_H`` where LEN counts INST,
PARAMS and the CRC, and the CRC-16 (polynomial 0x8005, initial value 0, MSB first) covers everything from the
first header byte up to the last parameter. Inside INST..PARAMS every ``FF FF FD`` is followed by a stuffing
byte ``FD`` on the wire; LEN counts the stuffed bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

HEADER = bytes([0xFF, 0xFF, 0xFD, 0x00])
BROADCAST_ID = 0xFE

PING = 0x01
READ = 0x02
WRITE = 0x03
REG_WRITE = 0x04
ACTION = 0x05
FACTORY_RESET = 0x06
REBOOT = 0x08
STATUS = 0x55
SYNC_READ = 0x82
SYNC_WRITE = 0x83
BULK_READ = 0x92
BULK_WRITE = 0x93

# Status-packet error field (low 7 bits); bit 7 is the hardware-alert flag.
ERR_NONE = 0x00
ERR_RESULT_FAIL = 0x01
ERR_INSTRUCTION = 0x02
ERR_CRC = 0x03
ERR_DATA_RANGE = 0x04
ERR_DATA_LENGTH = 0x05
ERR_DATA_LIMIT = 0x06
ERR_ACCESS = 0x07

_POLY = 0x8005


def crc16(data: bytes | bytearray | list[int], crc: int = 0) -> int:
    """CRC-16/BUYPASS as Protocol 2.0 uses it (poly 0x8005, init 0, not reflected, no final xor)."""
    for byte in data:
        crc ^= (byte & 0xFF) << 8
        for _ in range(8):
            crc = ((crc << 1) ^ _POLY) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Insert the 0xFD stuffing byte after every FF FF FD inside INST..PARAMS."""
    out = bytearray()
    for b in body:
        out.append(b)
        if len(out) >= 3 and out[-3:] == b"\xff\xff\xfd":
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Drop the stuffing byte of every FF FF FD FD inside INST..PARAMS."""
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if len(out) >= 3 and out[-3:] == b"\xff\xff\xfd" and i + 1 < len(body) and body[i + 1] == 0xFD:
            i += 1  # skip the stuffing byte
        i += 1
    return bytes(out)


def build_packet(dxl_id: int, instruction: int, params: bytes | list[int] = b"") -> bytes:
    """A complete wire packet (header, stuffed body, CRC) for an instruction or status."""
    if not 0 <= dxl_id <= 0xFE:
        raise ValueError(f"Dynamixel id must be in 0..254, got {dxl_id}")
    body = stuff(bytes([instruction]) + bytes(params))
    length = len(body) + 2
    frame = HEADER + bytes([dxl_id, length & 0xFF, length >> 8]) + body
    crc = crc16(frame)
    return frame + bytes([crc & 0xFF, crc >> 8])


def build_status(dxl_id: int, error: int = ERR_NONE, params: bytes | list[int] = b"") -> bytes:
    """A status packet: instruction 0x55, then the error byte, then the parameters."""
    return build_packet(dxl_id, STATUS, bytes([error]) + bytes(params))


@dataclass(frozen=True)
class Packet:
    dxl_id: int
    instruction: int
    params: bytes

    @property
    def error(self) -> int:
        """The error byte of a status packet."""
        if self.instruction != STATUS:
            raise ValueError("only status packets carry an error byte")
        return self.params[0]


class PacketError(ValueError):
    """A frame that is not a valid Protocol 2.0 packet (bad header, length or CRC)."""


def parse_packet(frame: bytes) -> Packet:
    """Parse one complete wire packet, checking header, length and CRC, and undo the byte stuffing."""
    frame = bytes(frame)
    if len(frame) < 10 or frame[:4] != HEADER:
        raise PacketError(f"not a Protocol 2.0 packet: {frame.hex(' ')}")
    length = frame[5] | (frame[6] << 8)
    if len(frame) != 7 + length:
        raise PacketError(f"length field says {7 + length} bytes, frame has {len(frame)}")
    crc = frame[-2] | (frame[-1] << 8)
    if crc16(frame[:-2]) != crc:
        raise PacketError(f"CRC mismatch: got {crc:04x}, computed {crc16(frame[:-2]):04x}")
    body = unstuff(frame[7:-2])
    return Packet(dxl_id=frame[4], instruction=body[0], params=body[1:])


def split_stream(buffer: bytearray) -> list[bytes]:
    """Cut complete packets off the front of a byte stream (bytes before a header are dropped).

    Whatever is left in `buffer` is an incomplete packet still arriving.
    """
    frames: list[bytes] = []
    while True:
        start = buffer.find(HEADER[:3])
        if start < 0:
            del buffer[: max(0, len(buffer) - 2)]
            return frames
        del buffer[:start]
        if len(buffer) < 7:
            return frames
        total = 7 + (buffer[5] | (buffer[6] << 8))
        if len(buffer) < total:
            return frames
        frames.append(bytes(buffer[:total]))
        del buffer[:total]


def le_bytes(value: int, length: int) -> bytes:
    """Little-endian two's-complement bytes, the register encoding of X-series motors."""
    return int(value).to_bytes(length, "little", signed=value < 0)


def from_le(data: bytes, signed: bool = False) -> int:
    return int.from_bytes(data, "little", signed=signed)
