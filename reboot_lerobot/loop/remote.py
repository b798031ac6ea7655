"""Actor on the robot, learner on a GPU machine, over LeRobot's gRPC transport (`lerobot.transport`).

The learner serves LeRobot's `LearnerService` RPCs with its own handlers; the actor streams whole in-hand
episodes to it (`SendTransitions`, chunked by `send_bytes_in_chunks`) and receives the latest policy weights
(`StreamParameters`). The learner owns the buffers, the VICE classifier, the replay dataset and the
checkpoints; the actor owns the robot, the reset policies and policy inference.

The learner's port is guarded, because a lab network is not a trusted one:
- it binds `transport.host` (default 127.0.0.1), never every interface unless asked;
- every call must carry the shared token (`reboot_lerobot.loop.transport_auth`), or it is answered
  UNAUTHENTICATED before any handler runs;
- episodes and weights travel as safetensors (tensors only, nothing is unpickled), each message is capped at
  4 MiB per chunk and at the size of the largest honest episode in all (`EpisodeSpec.max_bytes`);
- every episode is checked against the buffer's spec (`reboot_lerobot.loop.validation`) in the receiving
  thread: a bad one is answered INVALID_ARGUMENT, logged and counted, and never reaches a buffer or the
  dataset, while training goes on; the queue of accepted episodes is bounded;
- streams are bounded in all and per peer address below the thread pool's size, and a stream that sends
  nothing for `idle_s` or takes over `message_s` for one episode is dropped
  (`reboot_lerobot.loop.transport_guard`), so silent or half-open peers never starve `Ready` or the real
  actor; keepalive pings drop dead connections, and refusals are logged a few lines per 10 s with a count;
- the actor reconnects its weight stream and resends an episode the learner could not take (refused at a
  bound, dropped, unreachable) until `send_timeout_s`;
- `close()` stops the server; the trainer calls it on every exit path.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import torch

from reboot_lerobot.loop.episode import Episode
from reboot_lerobot.loop.transport_auth import call_metadata, token_interceptor
from reboot_lerobot.loop.transport_guard import RateLimitedLog, StreamGuard
from reboot_lerobot.loop.validation import EpisodeSpec, InvalidEpisode, validate_episode

logger = logging.getLogger(__name__)

_MAX_MESSAGE = 4 * 1024 * 1024  # LeRobot's transport cap; payloads are chunked (2 MiB) below it
_MAX_QUEUED = 64  # accepted episodes waiting for the training loop; the sender waits beyond that
_FIELDS = ("actions", "terminated", "truncated", "success", "dropped", "final_angle_deg", "is_eval")
_FRAME = "frames/"
# Pings on idle connections: a peer that does not answer one within the timeout is disconnected (half-open).
_KEEPALIVE = (("grpc.keepalive_time_ms", 10_000), ("grpc.keepalive_timeout_ms", 5_000),
              ("grpc.http2.ping_timeout_ms", 5_000), ("grpc.keepalive_permit_without_calls", 1),
              ("grpc.http2.max_pings_without_data", 0))
# the actor sends again
_RETRY_CODES = ("UNAVAILABLE", "RESOURCE_EXHAUSTED", "DEADLINE_EXCEEDED", "CANCELLED")


def episode_to_bytes(episode: Episode, is_eval: bool) -> bytes:
    from safetensors.torch import save

    tensors = {_FRAME + k: torch.from_numpy(np.ascontiguousarray(np.stack([f[k] for f in episode.frames])))
               for k in episode.frames[0]}
    tensors.update(
        actions=torch.from_numpy(np.stack(episode.actions).astype(np.float32)),
        terminated=torch.tensor(episode.terminated, dtype=torch.bool),
        truncated=torch.tensor(episode.truncated, dtype=torch.bool),
        success=torch.tensor(episode.success, dtype=torch.bool),
        dropped=torch.tensor(bool(episode.dropped)),
        final_angle_deg=torch.tensor(float(episode.final_angle_deg), dtype=torch.float64),
        is_eval=torch.tensor(bool(is_eval)),
    )
    return save(tensors)


def episode_from_bytes(data: bytes, spec: EpisodeSpec | None = None) -> tuple[Episode, bool]:
    """Decode one episode message; with `spec`, also check it. Raises `InvalidEpisode` on anything wrong."""
    from safetensors.torch import load

    if spec is not None and len(data) > spec.max_bytes:
        raise InvalidEpisode(f"message of {len(data)} bytes; the largest episode is {spec.max_bytes}")
    try:
        t = load(bytes(data))
    except Exception as e:  # noqa: BLE001 (SafetensorError and friends: not an episode message)
        raise InvalidEpisode(f"not an episode message ({type(e).__name__}: {e})") from None
    extra = sorted(k for k in t if k not in _FIELDS and not k.startswith(_FRAME))
    missing = sorted(set(_FIELDS) - set(t))
    if extra or missing or not any(k.startswith(_FRAME) for k in t):
        raise InvalidEpisode(f"message fields: missing {missing}, unexpected {extra}")
    actions = t["actions"]
    n = int(actions.shape[0]) if actions.ndim == 2 else -1
    frames_t = {k[len(_FRAME):]: v for k, v in t.items() if k.startswith(_FRAME)}
    for name in ("terminated", "truncated", "success"):
        if t[name].dtype != torch.bool or tuple(t[name].shape) != (n,):
            raise InvalidEpisode(f"{name} is {t[name].dtype} {tuple(t[name].shape)}; expected bool ({n},)")
    for name in ("dropped", "is_eval"):
        if t[name].dtype != torch.bool or t[name].ndim != 0:
            raise InvalidEpisode(f"{name} must be a bool scalar")
    if not t["final_angle_deg"].is_floating_point() or t["final_angle_deg"].ndim != 0:
        raise InvalidEpisode("final_angle_deg must be a float scalar")
    if n < 0 or any(v.ndim == 0 or v.shape[0] != n + 1 for v in frames_t.values()):
        raise InvalidEpisode(
            f"actions {tuple(actions.shape)} and frames "
            f"{ {k: tuple(v.shape) for k, v in frames_t.items()} } do not make T steps, T+1 frames"
        )
    arrays = {k: v.numpy() for k, v in frames_t.items()}
    episode = Episode(frames=[{k: v[i] for k, v in arrays.items()} for i in range(n + 1)],
                      actions=list(actions.numpy()), rewards=[0.0] * n,
                      terminated=[bool(x) for x in t["terminated"].tolist()],
                      truncated=[bool(x) for x in t["truncated"].tolist()],
                      success=[bool(x) for x in t["success"].tolist()], dropped=bool(t["dropped"]),
                      final_angle_deg=float(t["final_angle_deg"]))
    if spec is not None:
        validate_episode(episode, spec, fewer_keys=bool(t["is_eval"]))
    return episode, bool(t["is_eval"])


def weights_to_bytes(state_dict: dict[str, torch.Tensor]) -> bytes:
    from safetensors.torch import save

    return save({k: v.detach().cpu().contiguous().clone() for k, v in state_dict.items()})


def weights_from_bytes(data: bytes) -> dict[str, torch.Tensor]:
    from safetensors.torch import load

    return load(bytes(data))


class LearnerEndpoint:
    """Learner side: the `LearnerService` RPCs on `host:port`; checked episodes in, weights out."""

    def __init__(self, host: str, port: int, token: str, spec: EpisodeSpec, push_every_s: float = 2.0,
                 idle_s: float = 30.0, message_s: float = 120.0, max_per_peer: int = 2, max_streams: int = 8,
                 keepalive: tuple[tuple[str, int], ...] = _KEEPALIVE):
        import grpc
        from lerobot.transport import services_pb2_grpc

        self.spec = spec
        self.push_every_s = push_every_s
        self.rejected = 0  # episodes refused (malformed, wrong spec, non-finite, oversized)
        self._shutdown = threading.Event()
        self._episodes: queue.Queue = queue.Queue(maxsize=_MAX_QUEUED)
        self._cond = threading.Condition()
        self._weights: bytes | None = None
        self._version = 0
        self.log = RateLimitedLog(logger)
        self.guard = StreamGuard(self.log, max_streams=max_streams, max_per_peer=max_per_peer, idle_s=idle_s,
                                 message_s=message_s)
        self._server = grpc.server(ThreadPoolExecutor(max_workers=self.guard.pool_size),
                                   interceptors=[token_interceptor(token, self.log)],
                                   maximum_concurrent_rpcs=8 * self.guard.pool_size,
                                   options=[("grpc.max_receive_message_length", _MAX_MESSAGE),
                                            ("grpc.max_send_message_length", _MAX_MESSAGE),
                                            ("grpc.http2.min_recv_ping_interval_without_data_ms", 5_000),
                                            *keepalive])
        services_pb2_grpc.add_LearnerServiceServicer_to_server(_service(self), self._server)
        try:
            self.port = self._server.add_insecure_port(f"{host}:{port}")
        except RuntimeError:
            self.port = 0
        if self.port == 0:
            self.guard.close()
            raise OSError(
                f"could not listen on {host}:{port}; pick a free --transport.port (and a --transport.host "
                "that is an address of this machine)"
            )
        self._server.start()
        logger.info("learner listening on %s:%d (token required)", host, self.port)

    # ---- server side ---------------------------------------------------------------------------------------
    def _reject(self, context, code, reason: str) -> None:
        self.rejected += 1
        self.log.warning("rejected", "rejected an episode from %s: %s", context.peer(), reason)
        context.abort(code, f"episode rejected: {reason}")

    def _receive(self, request_iterator, context) -> None:
        import grpc

        stream = self.guard.admit(context, "SendTransitions", receiving=True)
        if stream is None:
            context.abort(grpc.StatusCode.RESOURCE_EXHAUSTED, "too many streams from this peer; retry later")
        try:
            self._receive_on(stream, request_iterator, context)
        except grpc.RpcError:
            if not stream.dropped:  # cancelled by the reaper: the client sees CANCELLED, nothing to add
                raise
        finally:
            self.guard.release(stream)

    def _receive_on(self, stream, request_iterator, context) -> None:
        import grpc
        from lerobot.transport import services_pb2

        state = services_pb2.TransferState
        buf = bytearray()
        for item in request_iterator:
            if self._shutdown.is_set():
                return
            stream.received(
                item.transfer_state == state.TRANSFER_BEGIN, item.transfer_state == state.TRANSFER_END
            )
            if item.transfer_state == state.TRANSFER_BEGIN:
                buf = bytearray(item.data)
            elif item.transfer_state in (state.TRANSFER_MIDDLE, state.TRANSFER_END):
                buf += item.data
            else:
                self._reject(
                    context, grpc.StatusCode.INVALID_ARGUMENT, f"transfer state {item.transfer_state}"
                )
            if len(buf) > self.spec.max_bytes:
                self._reject(context, grpc.StatusCode.RESOURCE_EXHAUSTED,
                             f"message over {self.spec.max_bytes} bytes, the largest episode")
            if item.transfer_state == state.TRANSFER_END:
                # this side is working (checking, waiting for queue room): not the peer's idle
                stream.busy = True
                try:
                    episode = episode_from_bytes(bytes(buf), self.spec)
                except InvalidEpisode as e:
                    self._reject(context, grpc.StatusCode.INVALID_ARGUMENT, str(e))
                buf = bytearray()
                if not self._queue(episode):
                    self._reject(context, grpc.StatusCode.RESOURCE_EXHAUSTED, "the learner is 60 s behind")
                stream.received(False, False)
                stream.busy = False

    def _queue(self, episode: tuple[Episode, bool], wait_s: float = 60.0) -> bool:
        """Hand a checked episode to the training loop; False when it has no room for `wait_s` or is
        closing."""
        deadline = time.monotonic() + wait_s
        while not self._shutdown.is_set() and time.monotonic() < deadline:
            try:
                self._episodes.put(episode, timeout=0.5)
                return True
            except queue.Full:
                continue
        return False

    def _stream_weights(self, context):
        import grpc
        from lerobot.transport import services_pb2
        from lerobot.transport.utils import send_bytes_in_chunks

        stream = self.guard.admit(context, "StreamParameters", receiving=False)
        if stream is None:
            context.abort(grpc.StatusCode.RESOURCE_EXHAUSTED, "too many streams from this peer; retry later")
        sent = 0
        try:
            while not self._shutdown.is_set() and context.is_active():
                with self._cond:
                    self._cond.wait_for(
                        lambda s=sent: self._version != s or self._shutdown.is_set(), timeout=0.5
                    )
                    data, version = self._weights, self._version
                if data is None or version == sent or self._shutdown.is_set():
                    continue
                yield from send_bytes_in_chunks(data, services_pb2.Parameters, log_prefix="[reboot learner]")
                sent = version
                self._shutdown.wait(self.push_every_s)
        finally:
            self.guard.release(stream)

    def actor_connected(self) -> bool:
        """Whether an actor holds the weight stream now (it does for its whole run)."""
        return self.guard.active("StreamParameters") > 0

    # ---- training loop side --------------------------------------------------------------------------------
    def next_episode(self, timeout: float | None = None) -> tuple[Episode, bool]:
        """Block until the actor's next (already checked) episode arrives; returns (episode, is_eval)."""
        try:
            return self._episodes.get(timeout=timeout)
        except queue.Empty:
            raise TimeoutError(
                f"no episode from the actor within {timeout} s ({self.rejected} rejected); is "
                f"reboot-train --transport.role=actor running, pointed at this port, with the same "
                f"token?"
            ) from None

    def publish(self, state_dict: dict[str, torch.Tensor]) -> None:
        data = weights_to_bytes(state_dict)
        with self._cond:
            self._weights, self._version = data, self._version + 1
            self._cond.notify_all()

    def close(self) -> None:
        """Stop serving (idempotent); called on every exit path of the trainer."""
        self._shutdown.set()
        with self._cond:
            self._cond.notify_all()
        self.guard.close()
        self._server.stop(grace=1).wait(5)


def _service(endpoint: LearnerEndpoint):
    import grpc
    from lerobot.transport import services_pb2, services_pb2_grpc

    class _LearnerService(services_pb2_grpc.LearnerServiceServicer):
        def Ready(self, request, context):  # noqa: N802 (gRPC names)
            return services_pb2.Empty()

        def StreamParameters(self, request, context):  # noqa: N802
            yield from endpoint._stream_weights(context)

        def SendTransitions(self, request_iterator, context):  # noqa: N802
            endpoint._receive(request_iterator, context)
            return services_pb2.Empty()

        def SendInteractions(self, request_iterator, context):  # noqa: N802
            context.abort(grpc.StatusCode.UNIMPLEMENTED, "this learner takes episodes (SendTransitions) only")

    return _LearnerService()


class ActorEndpoint:
    """Actor side: sends finished episodes; a background thread keeps the latest weights the learner pushed
    and reconnects the weight stream whenever it ends (the learner dropped it, the connection died)."""

    def __init__(self, host: str, port: int, token: str, connect_timeout_s: float = 60.0,
                 send_timeout_s: float = 300.0):
        import grpc
        from lerobot.transport import services_pb2, services_pb2_grpc
        from lerobot.transport.utils import grpc_channel_options

        self._grpc, self._pb2 = grpc, services_pb2
        self._where = f"{host}:{port}"
        self._metadata = call_metadata(token)
        self.send_timeout_s = send_timeout_s
        self._channel = grpc.insecure_channel(self._where, [*grpc_channel_options(), *_KEEPALIVE])
        self._stub = services_pb2_grpc.LearnerServiceStub(self._channel)
        deadline = time.time() + connect_timeout_s
        while True:
            try:
                self._stub.Ready(services_pb2.Empty(), timeout=5, metadata=self._metadata)
                break
            except grpc.RpcError as e:
                if e.code() == grpc.StatusCode.UNAUTHENTICATED:
                    self._channel.close()
                    raise PermissionError(
                        f"the learner at {host}:{port} refused this actor's token; set the same "
                        "REBOOT_TRANSPORT_TOKEN (or --transport.token_file) on both"
                    ) from e
                if time.time() > deadline:
                    self._channel.close()
                    raise ConnectionError(
                        f"no learner answered at {host}:{port} within {connect_timeout_s} s "
                        f"({e.code().name}); start reboot-train --transport.role=learner "
                        f"there first"
                    ) from e
                time.sleep(0.5)
        self._shutdown = threading.Event()
        self._weights: queue.Queue = queue.Queue()
        self._thread = threading.Thread(target=self._receive, name="reboot-actor-params", daemon=True)
        self._thread.start()

    def _receive(self) -> None:
        from lerobot.transport.utils import receive_bytes_in_chunks

        wait = 0.5
        while not self._shutdown.is_set():
            try:
                stream = self._stub.StreamParameters(self._pb2.Empty(), metadata=self._metadata)
                receive_bytes_in_chunks(
                    stream, self._weights, self._shutdown, log_prefix="[reboot actor] parameters"
                )
                wait = 0.5
            except self._grpc.RpcError as e:
                if self._shutdown.is_set():
                    return
                if e.code() == self._grpc.StatusCode.UNAUTHENTICATED:
                    logger.error("the learner refused the weight stream: %s", e.details())
                    return
                logger.warning(
                    "weight stream from the learner ended (%s); reconnecting in %.1f s", e.code().name, wait
                )
            self._shutdown.wait(wait)
            wait = min(wait * 2, 10.0)

    def send_episode(self, episode: Episode, is_eval: bool = False) -> bool:
        """Send one episode; False (logged) when the learner rejected it as invalid. An episode the learner
        could not take (at its stream bound, dropped, unreachable) is sent again until `send_timeout_s`."""
        from lerobot.transport.utils import send_bytes_in_chunks

        data = episode_to_bytes(episode, is_eval)
        deadline, wait = time.monotonic() + self.send_timeout_s, 0.2
        while True:
            try:
                self._stub.SendTransitions(
                    send_bytes_in_chunks(data, self._pb2.Transition, log_prefix="[reboot actor]"),
                    metadata=self._metadata,
                    timeout=max(deadline - time.monotonic(), 1.0),
                )
                return True
            except self._grpc.RpcError as e:
                if e.code() == self._grpc.StatusCode.INVALID_ARGUMENT:
                    logger.error("the learner rejected an episode: %s", e.details())
                    return False
                if e.code().name not in _RETRY_CODES or time.monotonic() + wait > deadline:
                    raise ConnectionError(
                        f"the learner at {self._where} did not take an episode within "
                        f"{self.send_timeout_s:g} s ({e.code().name}: {e.details()}); is it "
                        f"still running?"
                    ) from e
                logger.warning("the learner did not take an episode (%s: %s); sending it again in %.1f s",
                               e.code().name, e.details(), wait)
                time.sleep(wait)
                wait = min(wait * 2, 5.0)

    def latest_weights(self) -> dict[str, Any] | None:
        """The newest weights received since the last call (None if nothing new)."""
        from lerobot.rl.queue import get_last_item_from_queue

        data = get_last_item_from_queue(self._weights, block=False)
        return None if data is None else weights_from_bytes(data)

    def close(self) -> None:
        self._shutdown.set()
        self._channel.close()
