"""The acting step the local loop and the remote actor share, and the policy settings the loop fills: fast
checks with stand-ins for the robot (no simulator)."""

from __future__ import annotations

import logging

import pytest
from lerobot_policy_rlpd import RLPDConfig

from reboot_lerobot.loop.acting import Acting
from reboot_lerobot.loop.config import ResetConfig
from reboot_lerobot.loop.episode import Episode
from reboot_lerobot.loop.policy_setup import log_overrides, loop_filled
from reboot_lerobot.reset.mixture import ResetResult
from reboot_lerobot.tasks import EVAL_SEED_BASE


class _Resets:
    def __init__(self, outcomes: list[bool], eval_ready: set[int] | None = None):
        self.outcomes = list(outcomes)
        self.eval_ready = eval_ready
        self.eval_seeds: list[int] = []

    def __call__(self) -> ResetResult:
        return ResetResult(success=self.outcomes.pop(0), attempts=2, steps=0, policies=[])

    def for_eval(self, seed: int) -> bool:
        self.eval_seeds.append(seed)
        return self.eval_ready is None or seed in self.eval_ready


class _Actor:
    robot = None

    def __init__(self):
        self.calls: list[tuple[bool, int]] = []

    def episode(self, explore: bool, env_steps: int) -> Episode:
        self.calls.append((explore, env_steps))
        return Episode()


def _counters() -> dict:
    return {"reset_attempts": 0, "reset_failures": 0}


def test_a_failed_reset_gives_no_episode_and_too_many_in_a_row_stop_the_run() -> None:
    actor, counters = _Actor(), _counters()
    acting = Acting(actor, _Resets([False, True, False, False, False]),
                    ResetConfig(mode="oracle", max_consecutive_failures=3), eval_episodes=1)
    assert acting.training_episode(0, counters) is None
    assert acting.training_episode(0, counters) is not None and actor.calls == [(True, 0)]
    assert acting.training_episode(15, counters) is None and acting.training_episode(15, counters) is None
    with pytest.raises(RuntimeError, match="3 resets in a row"):
        acting.training_episode(15, counters)
    assert counters == {"reset_attempts": 10, "reset_failures": 4}


def test_evaluation_starts_from_the_fixed_evaluation_seeds_and_skips_a_failed_reset() -> None:
    actor = _Actor()
    resets = _Resets([], eval_ready={EVAL_SEED_BASE, EVAL_SEED_BASE + 2})
    episodes = Acting(actor, resets, ResetConfig(mode="oracle"), eval_episodes=3).evaluation(env_steps=45)
    assert resets.eval_seeds == [EVAL_SEED_BASE, EVAL_SEED_BASE + 1, EVAL_SEED_BASE + 2]
    assert len(episodes) == 2 and actor.calls == [(False, 45), (False, 45)]


def test_each_policy_setting_the_loop_replaces_is_logged(caplog) -> None:
    given = RLPDConfig(push_to_hub=False, backup_entropy=True)
    with caplog.at_level(logging.INFO, logger="reboot_lerobot.loop.policy_setup"):
        log_overrides(given, loop_filled("vice", -10.0))
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2, lines  # push_to_hub was already false
    assert lines[0].startswith("policy.backup_entropy: given True, the loop uses False (")
    assert lines[1].startswith("policy.reward_floor: given None, the loop uses -10.0 (")


def test_a_fine_tuned_policy_is_tuned_by_its_checkpoints_compile_flag(tmp_path) -> None:
    """The checkpoint's `compile` decides the learner's numerics on fine-tune, so the tuning reads it
    there."""
    import json
    from types import SimpleNamespace

    from reboot_lerobot.loop.policy_setup import policy_compiles

    (tmp_path / "config.json").write_text(json.dumps({"type": "rlpd", "compile": True}))
    fine_tuned = SimpleNamespace(learner=SimpleNamespace(fine_tune_from=str(tmp_path)),
                                 policy=SimpleNamespace(compile=False))
    assert policy_compiles(fine_tuned) is True
    fresh = SimpleNamespace(
        learner=SimpleNamespace(fine_tune_from=None), policy=SimpleNamespace(compile=False)
    )
    assert policy_compiles(fresh) is False


def test_a_fine_tuned_policy_logs_each_given_setting_it_keeps_from_its_checkpoint(caplog) -> None:
    import logging

    from lerobot_policy_rlpd import RLPDConfig

    from reboot_lerobot.loop.policy_setup import log_kept_settings

    checkpoint = RLPDConfig(push_to_hub=False, actor_hidden_dims=[32, 32])
    given = RLPDConfig(push_to_hub=False, actor_hidden_dims=[64, 64], utd_ratio=2)  # utd: a run setting
    with caplog.at_level(logging.INFO, logger="reboot_lerobot.loop.policy_setup"):
        assert log_kept_settings(given, checkpoint) == ["actor_hidden_dims"]
    assert "policy.actor_hidden_dims: given [64, 64]" in caplog.text and "keeps" in caplog.text
    assert log_kept_settings(RLPDConfig(push_to_hub=False), checkpoint) == []  # nothing given, nothing logged
