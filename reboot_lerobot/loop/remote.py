"""Actor on the robot, learner on a GPU machine, over LeRobot's own gRPC transport (`lerobot.transport`).

The learner serves LeRobot's `LearnerService`; the actor streams whole in-hand episodes to it
(`SendTransitions`, chunked by `send_bytes_in_chunks`) and receives the latest policy weights
(`StreamParameters`). Episodes travel as plain tensors (`torch.save`, loaded with `weights_only=True`), so
nothing executable crosses the wire. The learner owns the buffers, the VICE classifier, the replay dataset and
the checkpoints; the actor owns the robot, the reset policies and policy inference.
"""

from __future__ import annotations

import io
import logging
import queue
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import torch

from reboot_lerobot.loop.episode import Episode

logger = logging.getLogger(__name__)

_MAX_MESSAGE = 4 * 1024 * 1024  # LeRobot's transport cap; payloads are chunked below it


def episode_to_bytes(episode: Episode, is_eval: bool) -> bytes:
    frames = {k: torch.from_numpy(np.stack([f[k] for f in episode.frames])) for k in episode.frames[0]}
    payload = {
        "frames": frames,
        "actions": torch.from_numpy(np.stack(episode.actions).astype(np.float32)),
        "terminated": torch.tensor(episode.terminated, dtype=torch.bool),
        "truncated": torch.tensor(episode.truncated, dtype=torch.bool),
        "success": torch.tensor(episode.success, dtype=torch.bool),
        "dropped": bool(episode.dropped),
        "final_angle_deg": float(episode.final_angle_deg),
        "is_eval": bool(is_eval),
    }
    buf = io.BytesIO()
    torch.save(payload, buf)
    return buf.getvalue()


def episode_from_bytes(data: bytes) -> tuple[Episode, bool]:
    p = torch.load(io.BytesIO(data), weights_only=True)
    n = int(p["actions"].shape[0])
    frames = [{k: v[i].numpy() for k, v in p["frames"].items()} for i in range(n + 1)]
    episode = Episode(frames=frames, actions=list(p["actions"].numpy()), rewards=[0.0] * n,
                      terminated=p["terminated"].tolist(), truncated=p["truncated"].tolist(),
                      success=p["success"].tolist(), dropped=bool(p["dropped"]),
                      final_angle_deg=float(p.get("final_angle_deg", float("nan"))))
    return episode, bool(p["is_eval"])


class LearnerEndpoint:
    """Learner side: LeRobot's `LearnerService` on `host:port`; episodes in, weights out."""

    def __init__(self, host: str = "0.0.0.0", port: int = 50051, push_every_s: float = 2.0):
        import grpc
        from lerobot.rl.learner_service import LearnerService
        from lerobot.transport import services_pb2_grpc

        self._shutdown = threading.Event()
        self._params: queue.Queue = queue.Queue()
        self._episodes: queue.Queue = queue.Queue()
        self._interactions: queue.Queue = queue.Queue()
        service = LearnerService(shutdown_event=self._shutdown, parameters_queue=self._params,
                                 seconds_between_pushes=push_every_s, transition_queue=self._episodes,
                                 interaction_message_queue=self._interactions, queue_get_timeout=0.05)
        self._server = grpc.server(ThreadPoolExecutor(max_workers=4),
                                   options=[("grpc.max_receive_message_length", _MAX_MESSAGE),
                                            ("grpc.max_send_message_length", _MAX_MESSAGE)])
        services_pb2_grpc.add_LearnerServiceServicer_to_server(service, self._server)
        self.port = self._server.add_insecure_port(f"{host}:{port}")
        if self.port == 0:
            raise OSError(f"could not listen on {host}:{port}; pick a free --transport.port")
        self._server.start()
        logger.info("learner listening on %s:%d", host, self.port)

    def next_episode(self, timeout: float | None = None) -> tuple[Episode, bool]:
        """Block until the actor's next episode arrives; returns (episode, is_eval)."""
        try:
            return episode_from_bytes(self._episodes.get(timeout=timeout))
        except queue.Empty:
            raise TimeoutError(f"no episode from the actor within {timeout} s; is reboot-train "
                               f"--transport.role=actor running and pointed at this port?") from None

    def publish(self, state_dict: dict[str, torch.Tensor]) -> None:
        from lerobot.transport.utils import state_to_bytes

        self._params.put(state_to_bytes({k: v.detach().cpu() for k, v in state_dict.items()}))

    def close(self) -> None:
        self._shutdown.set()
        self._server.stop(2)


class ActorEndpoint:
    """Actor side: sends finished episodes; a background thread keeps the latest weights the learner pushed."""

    def __init__(self, host: str = "127.0.0.1", port: int = 50051, connect_timeout_s: float = 60.0):
        import grpc
        from lerobot.rl.actor import learner_service_client
        from lerobot.transport import services_pb2

        self._grpc, self._pb2 = grpc, services_pb2
        self._stub, self._channel = learner_service_client(host=host, port=port)
        deadline = time.time() + connect_timeout_s
        while True:
            try:
                self._stub.Ready(services_pb2.Empty(), timeout=5)
                break
            except grpc.RpcError as e:
                if time.time() > deadline:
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
            receive_bytes_in_chunks(self._stub.StreamParameters(self._pb2.Empty()), self._weights, self._shutdown,
                                    log_prefix="[reboot actor] parameters")
        except self._grpc.RpcError as e:
            if not self._shutdown.is_set():
                logger.error("parameter stream from the learner ended: %s", e)

    def send_episode(self, episode: Episode, is_eval: bool = False) -> None:
        from lerobot.transport.utils import send_bytes_in_chunks

        data = episode_to_bytes(episode, is_eval)
        self._stub.SendTransitions(send_bytes_in_chunks(data, self._pb2.Transition, log_prefix="[reboot actor]"))

    def latest_weights(self) -> dict[str, Any] | None:
        """The newest weights received since the last call (None if nothing new)."""
        from lerobot.rl.queue import get_last_item_from_queue
        from lerobot.transport.utils import bytes_to_state_dict

        data = get_last_item_from_queue(self._weights, block=False)
        return None if data is None else bytes_to_state_dict(data)

    def close(self) -> None:
        self._shutdown.set()
        self._channel.close()
