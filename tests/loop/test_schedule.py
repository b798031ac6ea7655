"""The run schedule is the faster of the measured candidates, read back from the per-machine record when
there."""

from __future__ import annotations

import json

from reboot_lerobot.loop import schedule


def test_choose_schedule_measures_once_then_reads_the_machine_record(tmp_path, monkeypatch):
    calls = []

    def fake_measure(seconds, compile_, bf16):
        calls.append((compile_, bf16))
        return {"1x2": 30.0, "1x2-passive": 28.0, "2x1": 12.0} if compile_ else {"1x2": 14.0, "2x1": 16.5}

    monkeypatch.setattr(schedule, "measure_schedules", fake_measure)
    record = tmp_path / "schedules.json"
    first = schedule.choose_schedule(True, True, record=record)
    assert (first.jobs, first.threads, first.source) == (1, 2, "measured")
    again = schedule.choose_schedule(True, True, record=record)
    assert (again.jobs, again.threads) == (1, 2) and again.source.startswith("record") and len(calls) == 1
    eager = schedule.choose_schedule(False, False, record=record)  # other numerics: a record of their own
    assert (eager.jobs, eager.threads) == (2, 1) and len(calls) == 2
    assert len(json.loads(record.read_text())) == 2
    assert "2 runs side by side" in eager.describe() and "one run at a time" in first.describe()
    schedule.choose_schedule(True, True, record=record, measure=True)  # measure=True ignores the record
    assert len(calls) == 3


def test_candidates_are_all_cores_in_one_run_or_one_thread_per_run():
    assert schedule.candidate_schedules(2) == [(1, 2, False), (1, 2, True), (2, 1, False)]
    assert schedule.candidate_schedules(1) == [(1, 1, False)]
    assert schedule.best_of({"1x4": 3.0, "1x4-passive": 4.0, "4x1": 3.5}) == (1, 4, True)
    assert schedule.parse_name(schedule.schedule_name(2, 1)) == (2, 1, False)


def test_harness_takes_the_chosen_schedule_and_says_so(tmp_path, monkeypatch, capsys):
    from types import SimpleNamespace

    from reboot_lerobot.loop import harness

    seen = []

    def fake_choose(compile_, bf16, measure=False):
        seen.append((compile_, bf16))
        return schedule.Schedule(2, 1, {"1x2": 9.8, "2x1": 14.2}, "measured", "test machine")

    monkeypatch.setattr(harness, "choose_schedule", fake_choose)
    arm = harness.Arm("a", lambda seed, out: SimpleNamespace(policy=SimpleNamespace(compile=True,
                                                                                         bf16_matmul=False)))
    runs = [(arm, 0), (arm, 1)]
    out_of = {("a", s): tmp_path / "a" / f"seed{s}" for s in (0, 1)}
    assert harness.pick_schedule(runs, out_of, tmp_path) == (2, 1, False) and seen == [(True, False)]
    assert "2 runs side by side, 1 torch thread(s) each (measured" in capsys.readouterr().out
    assert json.loads((tmp_path / "schedule.json").read_text())["jobs"] == 2
    assert harness.pick_schedule(runs[:1], out_of, tmp_path)[0] == 1 and len(seen) == 1  # one run: no choice
