"""The learner's port stays available to the real actor under hostile token holders, half-open connections and
floods of refused calls (a hostile gRPC client on loopback each time)."""

from __future__ import annotations

import logging
import socket
import threading
import time

import grpc
import numpy as np
import pytest
from lerobot.transport import services_pb2, services_pb2_grpc
from test_reboot_remote import _free_port
from test_transport_security import SPEC, TOKEN, _episode

from reboot_lerobot.loop.remote import ActorEndpoint, LearnerEndpoint
from reboot_lerobot.loop.transport_auth import call_metadata

MD = call_metadata(TOKEN)
FAST_KEEPALIVE = (
    ("grpc.keepalive_time_ms", 500),
    ("grpc.keepalive_timeout_ms", 500),
    ("grpc.http2.ping_timeout_ms", 500),
    ("grpc.keepalive_permit_without_calls", 1),
    ("grpc.http2.max_pings_without_data", 0),
)


@pytest.fixture
def learner():
    endpoint = LearnerEndpoint("127.0.0.1", _free_port(), TOKEN, SPEC, push_every_s=0.05, idle_s=1.0,
                               message_s=2.0, keepalive=FAST_KEEPALIVE)
    try:
        yield endpoint
    finally:
        endpoint.close()


def _silent(stop: threading.Event, *chunks: services_pb2.Transition):
    """A request stream that sends `chunks`, then holds the stream open without sending."""
    yield from chunks
    stop.wait(30)


def _trickle(stop: threading.Event):
    """A message begun and never finished: one small chunk every 0.2 s (never idle)."""
    yield services_pb2.Transition(transfer_state=services_pb2.TransferState.TRANSFER_BEGIN, data=b"x")
    while not stop.wait(0.2):
        yield services_pb2.Transition(transfer_state=services_pb2.TransferState.TRANSFER_MIDDLE, data=b"x")


def _code(future) -> grpc.StatusCode:
    try:
        future.result(timeout=15)
    except grpc.RpcError as e:
        return e.code()
    return grpc.StatusCode.OK


def test_silent_token_holding_streams_never_starve_ready_and_are_dropped() -> None:
    # Idle streams are dropped after 8 s here: a starved pool would hold Ready past its 4 s deadline, a
    # healthy one answers long before (with margin for a loaded machine, where a 1 s idle limit made this
    # flaky).
    learner = LearnerEndpoint("127.0.0.1", _free_port(), TOKEN, SPEC, push_every_s=0.05, idle_s=8.0,
                              message_s=16.0, keepalive=FAST_KEEPALIVE)
    stop = threading.Event()
    try:
        with grpc.insecure_channel(f"127.0.0.1:{learner.port}") as channel:
            stub = services_pb2_grpc.LearnerServiceStub(channel)
            silent = [stub.SendTransitions.future(_silent(stop), metadata=MD) for _ in range(6)]
            try:
                time.sleep(0.3)
                t0 = time.monotonic()
                for _ in range(5):  # the real actor's Ready answers, from another connection
                    with grpc.insecure_channel(f"127.0.0.1:{learner.port}") as actor:
                        services_pb2_grpc.LearnerServiceStub(actor).Ready(services_pb2.Empty(), metadata=MD,
                                                                         timeout=4)
                assert time.monotonic() - t0 < 8  # all before the silent streams were dropped
                codes = [_code(f) for f in silent]
            finally:
                stop.set()
        # two per peer and method were admitted and dropped when idle; the other four refused at once
        assert sorted(c.name for c in codes) == ["CANCELLED"] * 2 + ["RESOURCE_EXHAUSTED"] * 4, codes
        # the client sees CANCELLED before the handler's thread has released its slot: wait for it
        deadline = time.monotonic() + 10
        while learner.guard.active() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert learner.guard.dropped == 2 and learner.guard.active() == 0
    finally:
        learner.close()


def test_a_message_that_never_ends_is_dropped_at_its_deadline(learner) -> None:
    stop = threading.Event()
    with grpc.insecure_channel(f"127.0.0.1:{learner.port}") as channel:
        stub = services_pb2_grpc.LearnerServiceStub(channel)
        t0 = time.monotonic()
        code = _code(stub.SendTransitions.future(_trickle(stop), metadata=MD))
        stop.set()
    assert code == grpc.StatusCode.CANCELLED and 1.8 < time.monotonic() - t0 < 6


def test_the_actor_sends_again_until_hostile_streams_are_dropped(learner) -> None:
    stop = threading.Event()
    with grpc.insecure_channel(f"127.0.0.1:{learner.port}") as channel:
        stub = services_pb2_grpc.LearnerServiceStub(channel)
        hostile = [stub.SendTransitions.future(_silent(stop), metadata=MD) for _ in range(2)]
        time.sleep(0.3)  # the peer's slots are taken (the actor is on the same address)
        actor = ActorEndpoint("127.0.0.1", learner.port, TOKEN, send_timeout_s=20)
        try:
            good = _episode()
            assert actor.send_episode(good)  # refused, retried, taken once the silent ones were dropped
            back, _ = learner.next_episode(timeout=5)
            np.testing.assert_array_equal(np.stack(back.actions), np.stack(good.actions))
        finally:
            stop.set()
            actor.close()
        assert [_code(f) for f in hostile] == [grpc.StatusCode.CANCELLED] * 2


class _FreezableProxy:
    """TCP proxy to the learner that can stop forwarding, leaving both TCP connections open (half-open
    peer)."""

    def __init__(self, target: int):
        self.frozen = threading.Event()
        self._listen = socket.create_server(("127.0.0.1", 0))
        self.port = self._listen.getsockname()[1]
        self._target = target
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._listen.accept()
            except OSError:
                return
            upstream = socket.create_connection(("127.0.0.1", self._target))
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    def _pipe(self, src: socket.socket, dst: socket.socket) -> None:
        try:
            while data := src.recv(65536):
                while self.frozen.is_set():
                    time.sleep(0.05)  # hold the bytes: no ack, no close
                dst.sendall(data)
        except OSError:
            pass

    def close(self) -> None:
        self._listen.close()


def test_a_half_open_actor_connection_is_dropped_and_the_actor_reconnects(learner) -> None:
    proxy = _FreezableProxy(learner.port)
    actor = ActorEndpoint("127.0.0.1", proxy.port, TOKEN, send_timeout_s=20)
    try:
        # generous deadlines: the loop exits as soon as the state is reached,
        deadline = time.monotonic() + 60
        while not learner.actor_connected() and time.monotonic() < deadline:  # and CI boxes are often loaded
            time.sleep(0.05)
        assert learner.actor_connected()
        proxy.frozen.set()  # the actor's side goes silent: pings to it get no answer
        deadline = time.monotonic() + 60
        while learner.actor_connected() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not learner.actor_connected()  # dropped by keepalive, its thread back in the pool
        with grpc.insecure_channel(f"127.0.0.1:{learner.port}") as other:
            services_pb2_grpc.LearnerServiceStub(other).Ready(services_pb2.Empty(), metadata=MD, timeout=30)
        proxy.frozen.clear()  # the network comes back: the actor reconnects its weight stream and sends
        assert actor.send_episode(_episode())
        learner.next_episode(timeout=60)
        deadline = time.monotonic() + 60
        while not learner.actor_connected() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert learner.actor_connected()
    finally:
        actor.close()
        proxy.close()


def test_a_flood_of_refused_calls_is_a_few_log_lines(learner, caplog) -> None:
    caplog.set_level(logging.WARNING, logger="reboot_lerobot")
    with grpc.insecure_channel(f"127.0.0.1:{learner.port}") as channel:
        stub = services_pb2_grpc.LearnerServiceStub(channel)
        for i in range(300):
            with pytest.raises(grpc.RpcError):
                stub.Ready(
                    services_pb2.Empty(), metadata=None if i % 2 else call_metadata("x" * 32), timeout=5
                )
    lines = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert learner.log.total["unauthenticated"] == 300
    assert 1 <= len(lines) <= 3, [r.getMessage() for r in lines]  # one 10 s window: 3 lines, the rest counted


def test_a_stream_waiting_for_the_learner_is_not_taken_for_an_idle_one(learner) -> None:
    while not learner._episodes.full():  # the training loop is behind: no room for the next episode
        learner._episodes.put_nowait(None)
    actor = ActorEndpoint("127.0.0.1", learner.port, TOKEN, send_timeout_s=20)
    try:
        sent = threading.Thread(target=actor.send_episode, args=(_episode(),))
        sent.start()
        time.sleep(2.0)  # twice the idle deadline, spent waiting for room on this side
        learner._episodes.get_nowait()
        sent.join(10)
        assert not sent.is_alive() and learner.guard.dropped == 0  # taken once, never dropped and resent
        assert learner._episodes.qsize() == learner._episodes.maxsize
    finally:
        actor.close()


def test_weight_streams_that_stop_reading_give_their_slot_to_the_newest(learner) -> None:
    """A peer that opens the weight stream and never reads holds no slot for good: a newer stream from the
    same address (an actor reconnecting) takes the oldest one's slot, and the actor gets the weights."""
    import torch

    learner.publish({"w": torch.zeros(4)})
    with grpc.insecure_channel(f"127.0.0.1:{learner.port}") as channel:
        stub = services_pb2_grpc.LearnerServiceStub(channel)
        stale = []
        for _ in range(2):  # opened one after the other, so the server admits them in this order
            stale.append(stub.StreamParameters(services_pb2.Empty(), metadata=MD, timeout=60))
            next(stale[-1])  # admitted, then never read again
        fresh = stub.StreamParameters(services_pb2.Empty(), metadata=MD, timeout=10)
        assert next(fresh).data  # the newest is served
        with pytest.raises(grpc.RpcError) as err:
            for _ in range(1000):
                next(stale[0])
        assert err.value.code() == grpc.StatusCode.CANCELLED
        assert learner.guard.active("StreamParameters") == 2 and learner.guard.dropped == 1
        fresh.cancel()
        stale[1].cancel()
