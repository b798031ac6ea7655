"""What a report says it ran on, and the project's own ROC-AUC (the one use scikit-learn had)."""

from __future__ import annotations

import json

import numpy as np

from reboot_lerobot.provenance import environment_record, lock_pins, write_environment
from reboot_lerobot.rates import wilson_interval
from reboot_lerobot.rewards.metrics import average_ranks, roc_auc


def test_environment_names_commit_cpu_and_locked_packages(tmp_path) -> None:
    env = environment_record()
    assert env["cpu"]["model"] and env["cpu"]["cores"] >= 1
    assert env["packages"]["mujoco"] and env["packages"]["torch"]
    assert env["commit"] is None or len(env["commit"]) == 40
    assert json.loads(write_environment(tmp_path).read_text())["packages"] == env["packages"]


def test_lock_pins_drop_markers_and_comments(tmp_path) -> None:
    lock = tmp_path / "lock.txt"
    lock.write_text("# header\n-e .\nTorch==2.11.0 ; sys_platform == 'linux'\n    # via x\nhf_xet==1.2\n")
    assert lock_pins(lock) == {"torch": "2.11.0", "hf-xet": "1.2"}


def test_roc_auc_counts_ties_as_half() -> None:
    np.testing.assert_array_equal(average_ranks(np.array([3.0, 1.0, 3.0, 2.0])), [3.5, 1.0, 3.5, 2.0])
    assert roc_auc(np.array([1, 1, 0, 0]), np.array([0.9, 0.8, 0.1, 0.2])) == 1.0
    assert roc_auc(np.array([1, 0]), np.array([0.5, 0.5])) == 0.5
    # 2 positives x 2 negatives: pairs (0.8 > 0.3), (0.8 > 0.6), (0.4 > 0.3), (0.4 < 0.6) -> 3 / 4
    assert roc_auc(np.array([1, 1, 0, 0]), np.array([0.8, 0.4, 0.3, 0.6])) == 0.75


def test_wilson_interval_is_sound_at_the_edges() -> None:
    lo, hi = wilson_interval(50, 50)
    assert hi == 1.0 and 0.9 < lo < 0.95
    lo, hi = wilson_interval(0, 20)
    assert lo == 0.0 and 0.1 < hi < 0.2
