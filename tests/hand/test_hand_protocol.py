"""Protocol 2.0 framing and the byte-level motor-chain emulator the real-hand tests run on."""

from __future__ import annotations

import random

import dynamixel_sdk as dxl
import pytest
from fakes.dynamixel_emulator import (
    GOAL_POSITION,
    PRESENT_POSITION,
    TORQUE_ENABLE,
    EmulatedChain,
    emulated_port,
)

from reboot_lerobot.hand import protocol2 as p2

# Packets worked out by hand from the e-Manual's Protocol 2.0 examples (ID 1).
PING_1 = "ff ff fd 00 01 03 00 01 19 4e"
PING_1_STATUS = "ff ff fd 00 01 07 00 55 00 06 04 26 65 5d"  # model 1030, firmware 38
READ_1_PRESENT = "ff ff fd 00 01 07 00 02 84 00 04 00 1d 15"  # READ addr 132, 4 bytes
READ_1_STATUS = "ff ff fd 00 01 08 00 55 00 a6 00 00 00 8c c0"  # value 166
WRITE_1_GOAL_512 = "ff ff fd 00 01 09 00 03 74 00 00 02 00 00 ca 89"  # WRITE addr 116 <- 512


def h(s: str) -> bytes:
    return bytes.fromhex(s)


def test_crc_matches_hand_computed_packets() -> None:
    for pkt in (PING_1, PING_1_STATUS, READ_1_PRESENT, READ_1_STATUS, WRITE_1_GOAL_512):
        frame = h(pkt)
        assert p2.crc16(frame[:-2]) == frame[-2] | (frame[-1] << 8)
    # CRC-16/BUYPASS check value of the standard test string.
    assert p2.crc16(b"123456789") == 0xFEE8


def test_crc_agrees_with_the_sdk_table_implementation() -> None:
    sdk = dxl.PacketHandler(2.0)
    rng = random.Random(0)
    for _ in range(300):
        data = [rng.randrange(256) for _ in range(rng.randrange(1, 80))]
        assert p2.crc16(data) == sdk.updateCRC(0, data, len(data))


def test_build_packets_byte_exact() -> None:
    assert p2.build_packet(1, p2.PING) == h(PING_1)
    assert p2.build_packet(1, p2.READ, [0x84, 0, 4, 0]) == h(READ_1_PRESENT)
    assert p2.build_packet(1, p2.WRITE, [0x74, 0, 0, 2, 0, 0]) == h(WRITE_1_GOAL_512)
    assert p2.build_status(1, 0, [0x06, 0x04, 0x26]) == h(PING_1_STATUS)
    assert p2.build_status(1, 0, [0xA6, 0, 0, 0]) == h(READ_1_STATUS)


def test_parse_checks_crc_length_and_header() -> None:
    pkt = p2.parse_packet(h(READ_1_STATUS))
    assert (pkt.dxl_id, pkt.instruction, pkt.error, p2.from_le(pkt.params[1:])) == (1, p2.STATUS, 0, 166)
    bad_crc = bytearray(h(PING_1))
    bad_crc[-1] ^= 0x01
    with pytest.raises(p2.PacketError, match="CRC"):
        p2.parse_packet(bytes(bad_crc))
    with pytest.raises(p2.PacketError, match="length"):
        p2.parse_packet(h(PING_1)[:-1] + b"\x00\x00")
    with pytest.raises(p2.PacketError, match="not a Protocol 2.0"):
        p2.parse_packet(b"\xff\xff\xff\x00" + h(PING_1)[4:])


def test_byte_stuffing_round_trip() -> None:
    # A parameter run FF FF FD must be stuffed with an extra FD and the length must count it.
    frame = p2.build_packet(3, p2.WRITE, [0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00])
    assert b"\xff\xff\xfd\xfd" in frame[7:]
    assert frame[5] == 10  # INST + 6 params + 1 stuffing byte + 2 CRC
    assert p2.parse_packet(frame).params == bytes([0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00])
    assert p2.unstuff(p2.stuff(b"\xff\xff\xfd\xff\xff\xfd")) == b"\xff\xff\xfd\xff\xff\xfd"


def test_split_stream_cuts_packets_and_keeps_the_partial_tail() -> None:
    buf = bytearray(b"\x00\x13" + h(PING_1) + h(WRITE_1_GOAL_512)[:9])
    frames = p2.split_stream(buf)
    assert frames == [h(PING_1)]
    buf.extend(h(WRITE_1_GOAL_512)[9:])
    assert p2.split_stream(buf) == [h(WRITE_1_GOAL_512)] and not buf


@pytest.fixture
def sdk_on_chain():
    chain = EmulatedChain(list(range(1, 17)), model="xm430-w350")
    with emulated_port("/dev/emulated0", chain):
        port = dxl.PortHandler("/dev/emulated0")
        assert port.openPort()
        yield chain, port, dxl.PacketHandler(2.0)
        port.closePort()


def test_sdk_ping_read_write_against_the_emulator(sdk_on_chain) -> None:
    chain, port, ph = sdk_on_chain
    model, comm, err = ph.ping(port, 5)
    assert (model, comm, err) == (1020, dxl.COMM_SUCCESS, 0)
    assert chain.wire[-1] == p2.build_packet(5, p2.PING)
    _, comm, _ = ph.ping(port, 40)  # no motor 40 on the bus
    assert comm == dxl.COMM_RX_TIMEOUT
    found, comm = ph.broadcastPing(port)
    assert comm == dxl.COMM_SUCCESS and sorted(found) == list(range(1, 17))
    # EEPROM is locked while torque is on, as on a real motor.
    assert ph.write1ByteTxRx(port, 2, TORQUE_ENABLE, 1)[1] == 0
    comm, err = ph.write4ByteTxRx(port, 2, 20, 100)
    assert comm == dxl.COMM_SUCCESS and err == p2.ERR_ACCESS
    comm, err = ph.write4ByteTxRx(port, 2, GOAL_POSITION, 3000)
    assert (comm, err) == (dxl.COMM_SUCCESS, 0)
    value, comm, err = ph.read4ByteTxRx(port, 2, PRESENT_POSITION)
    assert (value, comm, err) == (3000, dxl.COMM_SUCCESS, 0)
    # A value whose bytes contain FF FF FD. dynamixel_sdk 3.8.4 sends it unstuffed (its txPacket drops the
    # lengthened copy addStuffing makes); the frame's CRC is still valid, so the emulator takes it. The reply
    # is stuffed by the emulator and the SDK's removeStuffing must undo that.
    profile_velocity = 112
    assert ph.write4ByteTxRx(port, 2, profile_velocity, 0x00FDFFFF) == (dxl.COMM_SUCCESS, 0)
    assert b"\xff\xff\xfd\x00" in chain.wire[-1][7:]
    assert b"\xff\xff\xfd\xfd" in p2.build_status(2, 0, p2.le_bytes(0x00FDFFFF, 4))
    assert ph.read4ByteTxRx(port, 2, profile_velocity) == (0x00FDFFFF, dxl.COMM_SUCCESS, 0)


def test_sdk_group_sync_read_write_against_the_emulator(sdk_on_chain) -> None:
    chain, port, ph = sdk_on_chain
    for m in chain.motors.values():
        m.table[TORQUE_ENABLE] = 1
    writer = dxl.GroupSyncWrite(port, ph, GOAL_POSITION, 4)
    for i in range(1, 17):
        writer.addParam(i, list(p2.le_bytes(1000 + 10 * i, 4)))
    assert writer.txPacket() == dxl.COMM_SUCCESS
    sw = chain.writes_to(GOAL_POSITION)[-1]
    assert sw.instruction == p2.SYNC_WRITE and sw.dxl_id == p2.BROADCAST_ID
    reader = dxl.GroupSyncRead(port, ph, PRESENT_POSITION, 4)
    for i in range(1, 17):
        reader.addParam(i)
    assert reader.txRxPacket() == dxl.COMM_SUCCESS
    assert [reader.getData(i, PRESENT_POSITION, 4) for i in range(1, 17)] == [
        1000 + 10 * i for i in range(1, 17)
    ]
    chain.silent = True
    assert reader.txRxPacket() != dxl.COMM_SUCCESS
