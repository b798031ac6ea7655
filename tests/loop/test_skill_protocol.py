"""The skill protocol: the task's measured horizon, and numerics chosen by measurement per machine kind."""

from __future__ import annotations

import json

import pytest

from reboot_lerobot.loop import numerics
from reboot_lerobot.loop.skill import SKILL_EPISODE_STEPS, SkillScale, scale_for_task


def test_the_task_horizon_unless_one_is_given() -> None:
    s = SkillScale(numerics="as_set")
    assert scale_for_task(s, "t_pipe").episode_steps == SKILL_EPISODE_STEPS["t_pipe"]
    assert scale_for_task(SkillScale(numerics="as_set", episode_steps=77), "t_pipe").episode_steps == 77
    assert s.eval_episodes >= 50
    with pytest.raises(ValueError, match="numerics"):
        SkillScale(numerics="fast")


def test_bf16_is_not_a_candidate_without_bf16_instructions(monkeypatch) -> None:
    monkeypatch.setattr(numerics, "cpu_description", lambda: {"model": "x", "flags": ["avx2"]})
    assert set(numerics.candidates()) == {"float32_eager", "float32_compiled"}
    monkeypatch.setattr(numerics, "cpu_description", lambda: {"model": "x", "flags": ["avx2", "amx_bf16"]})
    assert "bf16_compiled" in numerics.candidates()


def test_a_recorded_measurement_picks_the_fastest(tmp_path, monkeypatch) -> None:
    record = tmp_path / "numerics.json"
    record.write_text(
        json.dumps({numerics.machine_key(): {"rates": {"float32_eager": 5.0, "float32_compiled": 7.5}}})
    )
    monkeypatch.setattr(
        numerics, "measure_numerics", lambda *a, **k: pytest.fail("measured despite a record")
    )
    chosen = numerics.choose_numerics(record)
    assert (chosen.name, chosen.compile, chosen.bf16_matmul) == ("float32_compiled", True, False)
    assert chosen.source.startswith("record")
    scale = scale_for_task(SkillScale(), "football")  # numerics=measured reads the default record: patch it
    assert scale.episode_steps == SKILL_EPISODE_STEPS["football"]


@pytest.fixture(autouse=True)
def _record_in_tmp(tmp_path, monkeypatch):
    """choose_numerics() with no argument reads the per-user record: point it at a filled temporary one."""
    record = tmp_path / "default_numerics.json"
    record.write_text(json.dumps({numerics.machine_key(): {"rates": {"float32_eager": 1.0}}}))
    monkeypatch.setattr(numerics, "NUMERICS_RECORD", record)
    defaults = list(numerics.choose_numerics.__defaults__)
    defaults[0] = record
    monkeypatch.setattr(numerics.choose_numerics, "__defaults__", tuple(defaults))
