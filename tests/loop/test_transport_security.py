"""The learner's port: loopback by default, a token on every call, every episode checked, garbage survived."""

from __future__ import annotations

import io
import socket
from pathlib import Path

import grpc
import numpy as np
import pytest
import torch
from lerobot.transport import services_pb2, services_pb2_grpc
from lerobot.transport.utils import send_bytes_in_chunks
from test_reboot_remote import _free_port

from reboot_lerobot.errors import DamagedFileError
from reboot_lerobot.loop.episode import Episode
from reboot_lerobot.loop.remote import LearnerEndpoint, episode_to_bytes
from reboot_lerobot.loop.transport_auth import TOKEN_ENV, call_metadata, load_token
from reboot_lerobot.loop.validation import EpisodeSpec

TOKEN = "0123456789abcdef0123456789abcdef"
SPEC = EpisodeSpec(frames={"observation.state": ((19,), np.dtype(np.float32)),
                           "observation.images.palm": ((8, 8, 3), np.dtype(np.uint8))},
                   action_dim=16, max_steps=4, action_low=np.full(16, -1.0), action_high=np.full(16, 1.0))


def _episode(steps: int = 3, **change) -> Episode:
    rng = np.random.default_rng(steps)
    frames = [
        {
            "observation.state": rng.normal(size=19).astype(np.float32),
            "observation.images.palm": rng.integers(0, 255, (8, 8, 3), dtype=np.uint8),
        }
        for _ in range(steps + 1)
    ]
    ep = Episode(frames=frames, actions=[rng.uniform(-1, 1, 16).astype(np.float32) for _ in range(steps)],
                 rewards=[0.0] * steps, terminated=[False] * steps, truncated=[False] * (steps - 1) + [True],
                 success=[False] * steps)
    for k, v in change.items():
        setattr(ep, k, v)
    return ep


@pytest.fixture
def learner():
    endpoint = LearnerEndpoint("127.0.0.1", _free_port(), TOKEN, SPEC, push_every_s=0.05)
    channel = grpc.insecure_channel(f"127.0.0.1:{endpoint.port}")
    try:
        yield endpoint, services_pb2_grpc.LearnerServiceStub(channel)
    finally:
        channel.close()
        endpoint.close()


def _send(stub, data: bytes, token: str | None = TOKEN) -> grpc.StatusCode:
    md = call_metadata(token) if token else None
    try:
        stub.SendTransitions(send_bytes_in_chunks(data, services_pb2.Transition), metadata=md, timeout=30)
    except grpc.RpcError as e:
        return e.code()
    return grpc.StatusCode.OK


def _message(drop: tuple[str, ...] = (), **tensors: torch.Tensor) -> bytes:
    """A well-formed episode message with some tensors replaced, added or dropped."""
    from safetensors.torch import load, save

    t = load(episode_to_bytes(_episode(), False))
    t.update(tensors)
    return save({k: v for k, v in t.items() if k not in drop})


BAD = {
    "extra frame key": _message(
        **{"frames/observation.images.overhead": torch.zeros(4, 8, 8, 3, dtype=torch.uint8)}
    ),
    "missing frame key": _message(drop=("frames/observation.images.palm",)),
    "unexpected field": _message(rewards=torch.zeros(3)),
    "missing field": _message(drop=("terminated",)),
    "wrong image shape": _message(
        **{"frames/observation.images.palm": torch.zeros(4, 9, 8, 3, dtype=torch.uint8)}
    ),
    "wrong state dtype": _message(**{"frames/observation.state": torch.zeros(4, 19, dtype=torch.float64)}),
    "frames do not match steps": _message(**{"frames/observation.state": torch.zeros(6, 19)}),
    "flags not bool": _message(terminated=torch.zeros(3, dtype=torch.uint8)),
    "NaN state": _message(**{"frames/observation.state": torch.full((4, 19), float("nan"))}),
    "inf action": episode_to_bytes(_episode(actions=[np.full(16, np.inf, np.float32)] * 3), False),
    "action out of bounds": episode_to_bytes(_episode(actions=[np.full(16, 5.0, np.float32)] * 3), False),
    "too long": episode_to_bytes(_episode(steps=6), False),
    "no done flag at the end": episode_to_bytes(_episode(truncated=[False] * 3), False),
    "done in the middle": episode_to_bytes(_episode(terminated=[True, False, False]), False),
}


def test_unauthenticated_calls_are_refused(learner) -> None:
    endpoint, stub = learner
    for md in (None, call_metadata("wrong-token-wrong-token-wrong"), (("authorization", TOKEN),)):
        with pytest.raises(grpc.RpcError) as err:
            stub.Ready(services_pb2.Empty(), metadata=md, timeout=10)
        assert err.value.code() == grpc.StatusCode.UNAUTHENTICATED
    assert _send(stub, episode_to_bytes(_episode(), False), token=None) == grpc.StatusCode.UNAUTHENTICATED
    endpoint.publish({"w": torch.ones(3)})
    with pytest.raises(grpc.RpcError) as err:  # nobody pulls the weights without the token
        next(iter(stub.StreamParameters(services_pb2.Empty(), timeout=10)))
    assert err.value.code() == grpc.StatusCode.UNAUTHENTICATED
    stub.Ready(services_pb2.Empty(), metadata=call_metadata(TOKEN), timeout=10)  # with it, it answers
    with pytest.raises(TimeoutError):
        endpoint.next_episode(timeout=0.2)  # nothing got in


def test_fuzzed_messages_never_reach_the_learner_and_it_keeps_serving(learner) -> None:
    endpoint, stub = learner
    rng = np.random.default_rng(0)
    codes = {}
    for i in range(8):  # random bytes, including a plausible safetensors length prefix
        junk = rng.integers(0, 256, int(rng.integers(1, 5000)), dtype=np.uint8).tobytes()
        if i % 2:
            junk = (len(junk) - 8).to_bytes(8, "little") + junk[8:]
        codes[f"random {i}"] = _send(stub, junk)
    pickled = io.BytesIO()
    # the old wire format: refused, not unpickled
    torch.save({"frames": {}, "actions": torch.zeros(1)}, pickled)
    codes["torch.save pickle"] = _send(stub, pickled.getvalue())
    for name, data in BAD.items():
        codes[name] = _send(stub, data)
    codes["oversized"] = _send(stub, b"\0" * (SPEC.max_bytes + 1))
    codes["over the 4 MiB message cap"] = _send(stub, b"\0" * (9 * 1024 * 1024))
    assert all(
        c in (grpc.StatusCode.INVALID_ARGUMENT, grpc.StatusCode.RESOURCE_EXHAUSTED) for c in codes.values()
    ), codes
    with pytest.raises(TimeoutError):
        endpoint.next_episode(timeout=0.2)
    assert endpoint.rejected >= len(codes) - 1
    good = _episode()
    assert _send(stub, episode_to_bytes(good, is_eval=True)) == grpc.StatusCode.OK  # still serving
    back, is_eval = endpoint.next_episode(timeout=10)
    assert is_eval and back.truncated == good.truncated
    np.testing.assert_array_equal(np.stack(back.actions), np.stack(good.actions))


def _listening_addresses(port: int) -> set[str]:
    """Local addresses (hex, as the kernel lists them) of the sockets listening on `port`."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not Path(table).exists():
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, hex_port = local.rsplit(":", 1)
            if state == "0A" and int(hex_port, 16) == port:
                found.add(addr)
    return found


def test_learner_binds_loopback_by_default(learner) -> None:
    endpoint, _ = learner
    if not Path("/proc/net/tcp").exists():
        pytest.skip("no /proc/net/tcp to read the listening address from")
    addrs = _listening_addresses(endpoint.port)
    # 127.0.0.1 (v4, or v4-mapped v6) only; the old learner listened on 0.0.0.0 whatever transport.host said
    loopback = {"0100007F", "0000000000000000FFFF00000100007F", "00000000000000000000000001000000"}
    assert addrs and addrs <= loopback, addrs


def test_token_comes_from_the_environment_or_a_file(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.delenv(TOKEN_ENV, raising=False)
    with pytest.raises(ValueError, match=TOKEN_ENV):
        load_token()
    monkeypatch.setenv(TOKEN_ENV, "short")
    with pytest.raises(ValueError, match="at least 16"):
        load_token()
    monkeypatch.setenv(TOKEN_ENV, TOKEN)
    assert load_token() == TOKEN
    f = tmp_path / "token"
    f.write_text("file-token-0123456789abcdef\n")
    f.chmod(0o600)
    assert load_token(str(f)) == "file-token-0123456789abcdef"


def test_learner_without_a_token_opens_no_port_and_a_failed_start_frees_it(
    tmp_path: Path, monkeypatch
) -> None:
    from test_reboot_loop import small_cfg

    from reboot_lerobot.loop.autonomous import RebootTrainer
    from reboot_lerobot.loop.config import PriorSourceConfig, TransportConfig

    port = _free_port()
    monkeypatch.delenv(TOKEN_ENV, raising=False)
    transport = TransportConfig(role="learner", port=port)
    with pytest.raises(ValueError, match=TOKEN_ENV):
        RebootTrainer(small_cfg("three_prong_pose_a", tmp_path / "a", transport=transport))
    monkeypatch.setenv(TOKEN_ENV, TOKEN)
    damaged = tmp_path / "damaged" / "meta"
    damaged.mkdir(parents=True)
    (damaged / "info.json").write_text('{"codebase_version": ')  # opened after the port, and refused
    prior = PriorSourceConfig(root=str(damaged.parent), reward="relabel")
    with pytest.raises(DamagedFileError):  # fails after the port opened ...
        RebootTrainer(small_cfg("three_prong_pose_a", tmp_path / "b", transport=transport, prior=[prior]))
    with socket.socket() as s:  # ... and the server was shut down: the port is free again
        s.bind(("127.0.0.1", port))
