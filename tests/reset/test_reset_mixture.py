"""The 80/20 reset-policy mixture and the reset runner's attempts, retries and failure counts."""

from __future__ import annotations

import math

import pytest

from reboot_lerobot.reset.mixture import MULTI_OBJECT, SINGLE_OBJECT, ResetMixture, ResetRunner


class _Policy:
    def __init__(self, name):
        self.name, self.resets = name, 0

    def reset(self):
        self.resets += 1

    def act(self, obs):
        return {"who": self.name}


class _Robot:
    def __init__(self):
        self.sent = []

    def get_observation(self):
        return {"t": len(self.sent)}

    def send_action(self, a):
        self.sent.append(a["who"])
        return a


def test_mixture_is_80_20_and_seeded():
    n = 20000
    mix = ResetMixture(_Policy("m"), _Policy("s"), p_multi=0.8, seed=0)
    picks = [mix.choose()[0] for _ in range(n)]
    k = picks.count(MULTI_OBJECT)
    # binomial(n, 0.8): 4 standard deviations is a false-alarm rate of ~6e-5
    assert abs(k - 0.8 * n) < 4 * math.sqrt(n * 0.8 * 0.2)
    assert set(picks) == {MULTI_OBJECT, SINGLE_OBJECT}
    again = ResetMixture(_Policy("m"), _Policy("s"), p_multi=0.8, seed=0)
    assert [again.choose()[0] for _ in range(200)] == picks[:200]


def test_mixture_validation():
    with pytest.raises(ValueError, match="p_multi"):
        ResetMixture(_Policy("m"), _Policy("s"), p_multi=1.5)
    with pytest.raises(ValueError, match="single-object"):
        ResetMixture(_Policy("m"), None, p_multi=0.8)


def test_runner_retries_and_counts():
    robot = _Robot()
    ready_after = {"m": 10**9, "s": 3}  # the multi-object policy is stuck in this state; the other succeeds

    def is_ready():
        return robot.sent.count("s") >= ready_after["s"]

    prepared = []
    runner = ResetRunner(robot, ResetMixture(_Policy("m"), _Policy("s"), p_multi=0.5, seed=3), is_ready,
                         max_steps=5, max_attempts=10, before_attempt=lambda r: prepared.append(1))
    res = runner.run()
    assert res.success and res.policies[-1] == SINGLE_OBJECT
    assert res.attempts == len(prepared) == len(res.policies)
    assert res.steps == 5 * (res.attempts - 1) + 3
    assert runner.successes == 1 and runner.failures == 0

    stuck = ResetRunner(_Robot(), ResetMixture(_Policy("m"), None, p_multi=1.0), lambda: False,
                        max_steps=4, max_attempts=2)
    res = stuck.run()
    assert not res.success and res.attempts == 2 and res.steps == 8 and stuck.failures == 1
    assert stuck.attempts_by_policy[MULTI_OBJECT] == 2
