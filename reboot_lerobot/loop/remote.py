"""Actor on the robot, learner on a GPU machine, over LeRobot's gRPC transport (`lerobot.transport`).

The learner serves LeRobot's `LearnerService` RPCs with its own handlers; the actor streams whole in-hand
episodes to it (`SendTransitions`, chunked by `send_bytes_in_chunks`) and receives the latest policy weights
(`StreamParameters`). The learner owns the buffers, the VICE classifier, the replay dataset and the checkpoints;
the actor owns the robot, the reset policies and policy inference.

The learner's port is guarded, because a lab network is not a trusted one:
- it binds `transport.host` (default 127.0.0.1), never every interface unless asked;
- every call must carry the shared token (`reboot_lerobot.loop.transport_auth`), or it is answered
  UNAUTHENTICATED before any handler runs;
- episodes and weights travel as safetensors (tensors only, nothing is unpickled), each message is capped at
  4 MiB per chunk and at the size of the largest honest episode in all (`EpisodeSpec.max_bytes`);
- every episode is checked against the buffer's spec (`reboot_lerobot.loop.validation`) in the receiving thread:
  a bad one is answered INVALID_ARGUMENT, logged and counted, and never reaches a buffer or the dataset, while
  training goes on; the queue of accepted episodes is bounded;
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
from reboot_lerobot.loop.validation import EpisodeSpec, InvalidEpisode, validate_episode

logger = logging.getLogger(__name__)

_MAX_MESSAGE = 4 * 1024 * 1024  # LeRobot's transport cap; payloads are chunked (2 MiB) below it
_MAX_QUEUED = 64  # accepted episodes waiting for the training loop; the sender waits beyond that
_FIELDS = ("actions", "terminated", "truncated", "success", "dropped", "final_angle_deg", "is_eval")
_FRAME = "frames/"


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
        raise InvalidEpisode(f"actions {tuple(actions.shape)} and frames "
                             f"{ {k: tuple(v.shape) for k, v in frames_t.items()} } do not make T steps, T+1 frames")
    arrays = {k: v.numpy() for k, v in frames_t.items()}
    episode = Episode(frames=[{k: v[i] for k, v in arrays.items()} for i in range(n + 1)],
                      actions=list(actions.numpy()), rewards=[0.0] * n,
                      terminated=[bool(x) for x in t["terminated"].tolist()],
                      truncated=[bool(x) for x in t["truncated"].tolist()],
                      success=[bool(x) for x in t["success"].tolist()], dropped=bool(t["dropped"]),
                      final_angle_deg=float(t["final_angle_deg"]))
    if spec is not None:
        validate_episode(episode, spec)
    return episode, bool(t["is_eval"])


def weights_to_bytes(state_dict: dict[str, torch.Tensor]) -> bytes:
    from safetensors.torch import save

    return save({k: v.detach().cpu().contiguous().clone() for k, v in state_dict.items()})


def weights_from_bytes(data: bytes) -> dict[str, torch.Tensor]:
    from safetensors.torch import load

    return load(bytes(data))


class LearnerEndpoint:
    """Learner side: the `LearnerService` RPCs on `host:port`; checked episodes in, weights out."""

    def __init__(self, host: str, port: int, token: str, spec: EpisodeSpec, push_every_s: float = 2.0):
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
        self._server = grpc.server(ThreadPoolExecutor(max_workers=4), interceptors=[token_interceptor(token)],
                                   options=[("grpc.max_receive_message_length", _MAX_MESSAGE),
                                            ("grpc.max_send_message_length", _MAX_MESSAGE)])
        services_pb2_grpc.add_LearnerServiceServicer_to_server(_service(self), self._server)
        try:
            self.port = self._server.add_insecure_port(f"{host}:{port}")
        except RuntimeError:
            self.port = 0
        if self.port == 0:
            raise OSError(f"could not listen on {host}:{port}; pick a free --transport.port (and a --transport.host "
                          "that is an address of this machine)")
        self._server.start()
        logger.info("learner listening on %s:%d (token required)", host, self.port)

    # ---- server side -----------------------------------------------------------------------------------------
    def _reject(self, context, code, reason: str) -> None:
        self.rejected += 1
        logger.warning("rejected an episode from %s: %s", context.peer(), reason)
        context.abort(code, f"episode rejected: {reason}")

    def _receive(self, request_iterator, context) -> None:
        import grpc
        from lerobot.transport import services_pb2

        state = services_pb2.TransferState
        buf = bytearray()
        for item in request_iterator:
            if self._shutdown.is_set():
                return
            if item.transfer_state == state.TRANSFER_BEGIN:
                buf = bytearray(item.data)
            elif item.transfer_state in (state.TRANSFER_MIDDLE, state.TRANSFER_END):
                buf += item.data
            else:
                self._reject(context, grpc.StatusCode.INVALID_ARGUMENT, f"transfer state {item.transfer_state}")
            if len(buf) > self.spec.max_bytes:
                self._reject(context, grpc.StatusCode.RESOURCE_EXHAUSTED,
                             f"message over {self.spec.max_bytes} bytes, the largest episode")
            if item.transfer_state == state.TRANSFER_END:
                try:
                    episode = episode_from_bytes(bytes(buf), self.spec)
                except InvalidEpisode as e:
                    self._reject(context, grpc.StatusCode.INVALID_ARGUMENT, str(e))
                buf = bytearray()
                try:
                    self._episodes.put(episode, timeout=60)
                except queue.Full:
                    self._reject(context, grpc.StatusCode.RESOURCE_EXHAUSTED, "the learner is 60 s behind")

    def _stream_weights(self, context):
        from lerobot.transport import services_pb2
        from lerobot.transport.utils import send_bytes_in_chunks

        sent = 0
        while not self._shutdown.is_set() and context.is_active():
            with self._cond:
                self._cond.wait_for(lambda s=sent: self._version != s or self._shutdown.is_set(), timeout=1.0)
                data, version = self._weights, self._version
            if data is None or version == sent or self._shutdown.is_set():
                continue
            yield from send_bytes_in_chunks(data, services_pb2.Parameters, log_prefix="[reboot learner]")
            sent = version
            self._shutdown.wait(self.push_every_s)

    # ---- training loop side ----------------------------------------------------------------------------------
    def next_episode(self, timeout: float | None = None) -> tuple[Episode, bool]:
        """Block until the actor's next (already checked) episode arrives; returns (episode, is_eval)."""
        try:
            return self._episodes.get(timeout=timeout)
        except queue.Empty:
            raise TimeoutError(f"no episode from the actor within {timeout} s ({self.rejected} rejected); is "
                               f"reboot-train --transport.role=actor running, pointed at this port, with the same "
                               f"token?") from None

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
    """Actor side: sends finished episodes; a background thread keeps the latest weights the learner pushed."""

    def __init__(self, host: str, port: int, token: str, connect_timeout_s: float = 60.0):
        import grpc
        from lerobot.rl.actor import learner_service_client
        from lerobot.transport import services_pb2

        self._grpc, self._pb2 = grpc, services_pb2
        self._metadata = call_metadata(token)
        self._stub, self._channel = learner_service_client(host=host, port=port)
        deadline = time.time() + connect_timeout_s
        while True:
            try:
                self._stub.Ready(services_pb2.Empty(), timeout=5, metadata=self._metadata)
                break
            except grpc.RpcError as e:
                if e.code() == grpc.StatusCode.UNAUTHENTICATED:
                    self._channel.close()
                    raise PermissionError(f"the learner at {host}:{port} refused this actor's token; set the same "
                                          "REBOOT_TRANSPORT_TOKEN (or --transport.token_file) on both") from e
                if time.time() > deadline:
                    self._channel.close()
                    raise ConnectionError(f"no learner answered at {host}:{port} within {connect_timeout_s} s "
                                          f"({e.code().name}); start reboot-train --transport.role=learner "
                                          f"there first") from e
                time.sleep(0.5)
        self._shutdown = threading.Event()
        self._weights: queue.Queue = queue.Queue()
        self._thread = threading.Thread(target=self._receive, name="reboot-actor-params", daemon=True)
        self._thread.start()

    def _receive(self) -> None:
        from lerobot.transport.utils import receive_bytes_in_chunks

        try:
            stream = self._stub.StreamParameters(self._pb2.Empty(), metadata=self._metadata)
            receive_bytes_in_chunks(stream, self._weights, self._shutdown, log_prefix="[reboot actor] parameters")
        except self._grpc.RpcError as e:
            if not self._shutdown.is_set():
                logger.error("parameter stream from the learner ended: %s", e)

    def send_episode(self, episode: Episode, is_eval: bool = False) -> bool:
        """Send one episode; False (logged) when the learner rejected it as invalid."""
        from lerobot.transport.utils import send_bytes_in_chunks

        data = episode_to_bytes(episode, is_eval)
        try:
            self._stub.SendTransitions(send_bytes_in_chunks(data, self._pb2.Transition, log_prefix="[reboot actor]"),
                                       metadata=self._metadata)
        except self._grpc.RpcError as e:
            if e.code() != self._grpc.StatusCode.INVALID_ARGUMENT:
                raise
            logger.error("the learner rejected an episode: %s", e.details())
            return False
        return True

    def latest_weights(self) -> dict[str, Any] | None:
        """The newest weights received since the last call (None if nothing new)."""
        from lerobot.rl.queue import get_last_item_from_queue

        data = get_last_item_from_queue(self._weights, block=False)
        return None if data is None else weights_from_bytes(data)

    def close(self) -> None:
        self._shutdown.set()
        self._channel.close()
