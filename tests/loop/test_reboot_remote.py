"""Actor and learner as two processes over LeRobot's gRPC transport (loopback), and the episode wire
format."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from test_reboot_loop import small_cfg

from reboot_lerobot.data import schemas as S
from reboot_lerobot.learner.metrics import read_eval_csv
from reboot_lerobot.loop.config import TransportConfig
from reboot_lerobot.loop.episode import Episode
from reboot_lerobot.loop.remote import episode_from_bytes, episode_to_bytes


def test_episode_round_trips_through_the_wire_format() -> None:
    rng = np.random.default_rng(0)
    frames = [{"observation.state": rng.normal(size=19).astype(np.float32),
               "observation.images.palm": rng.integers(0, 255, (8, 8, 3), dtype=np.uint8)} for _ in range(4)]
    ep = Episode(frames=frames, actions=[rng.normal(size=16).astype(np.float32) for _ in range(3)],
                 rewards=[0.0] * 3, terminated=[False, False, True], truncated=[False] * 3,
                 success=[False, True, False], dropped=True)
    back, is_eval = episode_from_bytes(episode_to_bytes(ep, is_eval=True))
    assert is_eval and back.dropped and back.terminated == ep.terminated and back.success == ep.success
    for a, b in zip(ep.frames, back.frames, strict=True):
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
    np.testing.assert_array_equal(np.stack(ep.actions), np.stack(back.actions))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _send_junk(port: int, stop: threading.Event) -> None:
    """Random bytes with the token, and calls without it, until `stop`."""
    import grpc
    from lerobot.transport import services_pb2, services_pb2_grpc
    from lerobot.transport.utils import send_bytes_in_chunks

    from reboot_lerobot.loop.transport_auth import call_metadata

    rng = np.random.default_rng(0)
    with grpc.insecure_channel(f"127.0.0.1:{port}") as channel:
        stub = services_pb2_grpc.LearnerServiceStub(channel)
        md = call_metadata("test-token-0123456789abcdef")
        while not stop.wait(0.3):
            for meta in (md, None):
                junk = rng.integers(0, 256, int(rng.integers(1, 3000)), dtype=np.uint8).tobytes()
                try:
                    stub.SendTransitions(send_bytes_in_chunks(junk, services_pb2.Transition), metadata=meta,
                                         timeout=10)
                except grpc.RpcError:
                    pass


def test_actor_streams_episodes_and_learner_trains_and_logs_every_evaluation(
    tmp_path: Path, monkeypatch
) -> None:
    monkeypatch.setenv("REBOOT_TRANSPORT_TOKEN", "test-token-0123456789abcdef")  # both sides read it
    port = _free_port()
    out = tmp_path / "learner"
    actor = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "reboot_lerobot.cli.train",
            "--transport.role=actor",
            f"--transport.port={port}",
            f"--output_dir={tmp_path / 'actor'}",
            "--task=three_prong_pose_a",
            "--robot.type=reboot_hand_sim",
            "--robot.image_size=32",
            "--reward.type=ground_truth",
            "--reset.mode=oracle",
            "--learner.use_images=false",
            "--learner.use_object_state=true",
            "--total_env_steps=60",
            "--episode_steps=15",
            "--start_steps=30",
            "--eval_every=30",
            "--eval_episodes=1",
            "--torch_threads=1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        cfg = small_cfg("three_prong_pose_a", out, transport=TransportConfig(role="learner", port=port,
                                                                             push_every_s=0.2, timeout_s=180))
        from reboot_lerobot.loop.autonomous import RebootTrainer

        trainer = RebootTrainer(cfg)
        endpoint = trainer.endpoint
        stop = threading.Event()
        junk = threading.Thread(target=_send_junk, args=(port, stop), daemon=True)
        junk.start()  # a hostile peer on the same port the whole time
        trainer.run()
        stop.set()
        junk.join(10)
        assert actor.wait(timeout=120) == 0, actor.stderr.read().decode()[-2000:]
    finally:
        if actor.poll() is None:
            actor.kill()
    assert endpoint.rejected > 0  # the junk reached the learner, was refused, and training went on
    table = pq.read_table(sorted((out / "replay" / "data").rglob("*.parquet")))
    final = table.column(S.IS_FINAL_OBS).to_numpy()
    assert int((~final).sum()) == 60 and final.sum() == 4  # the actor's 4 episodes, recorded by the learner
    assert trainer.counters["updates"] > 0
    rows = read_eval_csv(out / "eval.csv")
    # every round the actor ran is logged once, the one due at the last step too, as a local run logs them
    assert [r["env_steps"] for r in rows] == [30, 60] and [r["eval_episodes"] for r in rows] == [1, 1]
