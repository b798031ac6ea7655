"""The experiment harness on Ray: folders travel between nodes byte for byte, a dependent arm's prior crosses
nodes that share no disk, a killed worker is retried and resumes, progress lines stay parseable."""

from __future__ import annotations

import io
import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from test_reboot_loop import small_cfg

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.meta import read_reboot_meta
from reboot_lerobot.learner.metrics import read_eval_csv
from reboot_lerobot.loop.config import PriorSourceConfig
from reboot_lerobot.loop.harness import Arm, run_arms
from reboot_lerobot.loop.ray_runs import (
    NODE_STORAGE_ENV,
    ProgressPrinter,
    folder_digest,
    pack_folder,
    status_line,
    unpack_folder,
)

ray = pytest.importorskip("ray")


def _tree(root: Path) -> None:
    (root / "data" / "chunk-000").mkdir(parents=True)
    (root / "data" / "chunk-000" / "file-000.parquet").write_bytes(os.urandom(1000))
    (root / "meta").mkdir()
    (root / "meta" / "info.json").write_text('{"fps": 10}')


def test_a_folder_travels_byte_for_byte_and_nothing_different_is_overwritten(tmp_path: Path) -> None:
    _tree(tmp_path / "src")
    bundle = pack_folder(tmp_path / "src", "replay")
    assert unpack_folder(bundle, tmp_path / "dst")
    assert folder_digest(tmp_path / "dst") == folder_digest(tmp_path / "src")
    assert not unpack_folder(bundle, tmp_path / "dst")  # the same files: nothing written
    (tmp_path / "dst" / "meta" / "info.json").write_text('{"fps": 30}')  # a different dataset at the place
    assert unpack_folder(bundle, tmp_path / "dst")
    aside = [p for p in tmp_path.iterdir() if p.name.startswith("dst.set-aside-")]
    # set aside, kept
    assert len(aside) == 1 and (aside[0] / "meta" / "info.json").read_text() == '{"fps": 30}'
    bundle.files["meta/info.json"] = b"tampered"
    with pytest.raises(ValueError, match="sha256"):
        unpack_folder(bundle, tmp_path / "other")
    assert not (tmp_path / "other").exists()


def test_progress_piped_is_one_parseable_line_per_change() -> None:
    out = io.StringIO()
    printer = ProgressPrinter(stream=out)
    status = {"steps": 300, "total": 600, "success": 0.25, "elapsed_s": 60.0, "node": "n1"}
    lines = {("scratch", 0): status_line(("scratch", 0), "running", status),
             ("buffer_init", 0): status_line(("buffer_init", 0), "waiting", None)}
    printer.show(lines)
    printer.show(lines)
    later = {**status, "elapsed_s": 90.0}  # only the ETA changed: no new line
    printer.show({**lines, ("scratch", 0): status_line(("scratch", 0), "running", later)})
    text = out.getvalue().splitlines()
    assert len(text) == 2 and all(line.startswith("[run] ") for line in text)
    assert "steps 300/600" in text[0] and "last success 0.25" in text[0] and "ETA 1 min" in text[0]
    assert "\x1b" not in out.getvalue() and "\r" not in out.getvalue()


@pytest.fixture(scope="module")
def two_nodes(tmp_path_factory):
    """Two Ray nodes on this machine, each with a storage folder of its own (no shared path between them)."""
    from ray.cluster_utils import Cluster

    base = tmp_path_factory.mktemp("cluster")
    disks = {name: base / name for name in ("node_a", "node_b", "driver")}
    for d in disks.values():
        d.mkdir()
    cluster = Cluster(initialize_head=True, head_node_args={
        "num_cpus": 1, "resources": {"node_a": 1}, "env_vars": {NODE_STORAGE_ENV: str(disks["node_a"])}})
    cluster.add_node(num_cpus=1, resources={"node_b": 1}, env_vars={NODE_STORAGE_ENV: str(disks["node_b"])})
    ray.shutdown()  # a Ray an earlier test left running
    ray.init(address=cluster.address, log_to_driver=False)
    yield disks
    ray.shutdown()
    cluster.shutdown()


def _replay_steps(root: Path) -> int:
    t = pq.read_table(sorted((root / "data").rglob("*.parquet")))
    return int((~t.column(S.IS_FINAL_OBS).to_numpy()).sum())


def test_a_dependent_arm_gets_its_prior_across_nodes_without_a_shared_path(two_nodes, monkeypatch) -> None:
    disks = two_nodes
    monkeypatch.chdir(disks["driver"])
    root = Path("runs")
    source = Arm("source", lambda seed, o: small_cfg("three_prong_pose_a", o, seed=seed),
                 resources={"node_a": 0.01})
    prior = [PriorSourceConfig(root=str(root / "source" / "seed0" / "replay"), reward="relabel")]
    dependent = Arm("buffer_init", lambda seed, o: small_cfg("three_prong_pose_a", o, seed=seed, prior=prior),
                    after="source", resources={"node_b": 0.01})
    results = run_arms([(dependent, 0), (source, 0)], root, jobs=1)
    a, b, drv = (disks[n] / "runs" for n in ("node_a", "node_b", "driver"))
    trained = tuple({p.parts[-4:-2] for p in node.rglob("checkpoints/0*")} for node in (a, b))
    assert trained == ({("source", "seed0")}, {("buffer_init", "seed0")})  # each run trained on its own node
    # the prior was written out on node b from the object it received, the same files as on node a
    assert folder_digest(b / "source" / "seed0" / "replay") == folder_digest(
        a / "source" / "seed0" / "replay"
    )
    meta = read_reboot_meta(b / "buffer_init" / "seed0" / "replay")
    assert meta["prior_sources"][0]["root"].endswith("runs/source/seed0/replay")
    # the driver trained nothing and holds every result (and the prior, for a rerun's dependents)
    assert not list(drv.rglob("checkpoints/0*"))
    assert [r["env_steps"] for r in results["buffer_init"]] == [30, 60] and len(results["source"]) == 2
    assert (drv / "source" / "seed0" / "replay" / "meta" / "info.json").exists()
    # a rerun skips both finished runs
    again = run_arms([(dependent, 0), (source, 0)], root, jobs=1)
    assert again == results


def test_a_killed_worker_is_retried_and_the_run_resumes_with_nothing_lost_or_twice(
    two_nodes, monkeypatch
) -> None:
    disks = two_nodes
    monkeypatch.chdir(disks["driver"])
    root = Path("fault")
    arm = Arm("scratch", lambda seed, o: small_cfg("three_prong_pose_a", o, seed=seed, total_env_steps=90),
              resources={"node_a": 0.01})
    run_dir = disks["node_a"] / "fault" / "scratch" / "seed0"
    killed: dict[str, int] = {}

    def kill_after_first_checkpoint() -> None:
        deadline = time.time() + 300
        while time.time() < deadline:
            if list((run_dir / "checkpoints").glob("0*")) and (run_dir / "worker.json").exists():
                killed["pid"] = json.loads((run_dir / "worker.json").read_text())["pid"]
                os.kill(killed["pid"], signal.SIGKILL)
                return
            time.sleep(0.2)

    killer = threading.Thread(target=kill_after_first_checkpoint)
    killer.start()
    results = run_arms([(arm, 0)], root, jobs=1)
    killer.join()
    assert "pid" in killed
    # a second worker finished it
    assert json.loads((run_dir / "worker.json").read_text())["pid"] != killed["pid"]
    steps = [r["env_steps"] for r in read_eval_csv(run_dir / "eval.csv")]
    assert steps == [30, 60, 90] and [r["env_steps"] for r in results["scratch"]] == steps
    assert _replay_steps(run_dir / "replay") == 90  # every environment step once
    assert np.isfinite([r["success_rate"] for r in results["scratch"]]).all()
