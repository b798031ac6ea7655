"""Bad values stop at the door with the name of what is wrong: configs, prior data, buffers, losses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from fakes.replay_datasets import write_replay_dataset
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot_policy_rlpd import RLPDConfig

from reboot_lerobot.data import schemas as S
from reboot_lerobot.data.prior import PriorSource, PriorSpec, load_prior
from reboot_lerobot.data.writer import EpisodeWriter, ReplayWriter
from reboot_lerobot.hand.config_reboot_hand import RebootHandConfig
from reboot_lerobot.learner.buffer import ReplayBuffer
from reboot_lerobot.loop.config import (
    LearnerConfig,
    RebootTrainConfig,
    ResetConfig,
    RewardConfig,
    TransportConfig,
)

NAN, INF = float("nan"), float("inf")


def GROUND_TRUTH() -> RewardConfig:  # noqa: N802
    return RewardConfig(type="ground_truth")


@pytest.mark.parametrize(("make", "field"), [
    (lambda: LearnerConfig(prior_fraction=1.5), "learner.prior_fraction"),
    (lambda: LearnerConfig(prior_fraction=NAN), "learner.prior_fraction"),
    (lambda: ResetConfig(mode="oracle", p_multi=2.0), "reset.p_multi"),
    (lambda: TransportConfig(port=0), "transport.port"),
    (lambda: TransportConfig(timeout_s=0), "transport.timeout_s"),
    (lambda: RebootTrainConfig(reward=GROUND_TRUTH(), keep_checkpoints=0), "keep_checkpoints"),
    (lambda: RebootTrainConfig(reward=GROUND_TRUTH(), start_steps=-1), "start_steps"),
    (lambda: RebootTrainConfig(reward=GROUND_TRUTH(), policy=RLPDConfig(batch_size=0)), "batch_size"),
    (lambda: RebootHandConfig(max_relative_target=NAN), "max_relative_target"),
    (lambda: RebootHandConfig(max_relative_target=INF), "max_relative_target"),
    (lambda: RebootHandConfig(joint_lower=[NAN] * 16), "joint_lower"),
    (lambda: RebootHandConfig(joint_upper=[INF] * 16), "joint_upper"),
    (lambda: RebootHandConfig(joint_lower=[1.0] * 16, joint_upper=[0.0] * 16), "joint_lower"),
])
def test_config_rejects_bad_values_naming_the_field(make, field) -> None:
    """At construction, i.e. when the command line is parsed: before a robot connects, a port opens or a prior
    loads."""
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        make()


def _rlpd(**kw) -> RLPDConfig:
    return RLPDConfig(input_features={"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(3,))},
                      output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(2,))}, **kw)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        (dict(batch_size=0), "batch_size"),
        (dict(discount=0.0), "discount"),
        (dict(discount=NAN), "discount"),
        (dict(tau=0.0), "tau"),
        (dict(critic_lr=-1e-3), "critic_lr"),
        (dict(action_low=[-INF, -1.0]), "action_low"),
        (dict(action_high=[1.0, NAN]), "action_high"),
        (dict(init_temperature=0.0), "init_temperature"),
        (dict(num_critics=0), "num_critics"),
        (dict(utd_ratio=0), "utd_ratio"),
        (dict(discount=1.5), "discount"),
        (dict(init_temperature=-1.0), "init_temperature"),
    ],
)
def test_rlpd_config_rejects_bad_values(kw, field) -> None:
    with pytest.raises(ValueError, match=field):
        _rlpd(**kw)


def _write_one(root: Path, reward: float = 0.0, action: float = 0.0) -> Path:
    with EpisodeWriter(root, "local/prior", S.replay_features(16), background=False, card=False,
                       reboot_meta={"kind": "replay"}) as w:
        rw = ReplayWriter(w, "t_pipe")
        obs = {S.STATE: np.zeros(19, np.float32), S.image_key("overhead"): np.zeros((16, 16, 3), np.uint8),
               S.image_key("palm"): np.zeros((16, 16, 3), np.uint8)}
        for t in range(4):
            rw.add_step(obs, np.full(16, action if t == 2 else 0.0), reward if t == 1 else 0.0,
                        reward_source=S.RewardSource.VICE_FROZEN)
        rw.end_episode(obs, terminated=False, truncated=True)
    return root


@pytest.mark.parametrize(("kw", "feature"), [(dict(reward=NAN), "next.reward"), (dict(action=INF), "action")])
def test_prior_with_non_finite_values_is_refused(tmp_path: Path, kw, feature) -> None:
    root = _write_one(tmp_path / "p", **kw)
    with pytest.raises(ValueError, match=rf"prior dataset '{root}': {feature} is NaN or inf in 1 of 4 rows"):
        load_prior([PriorSource(root=str(root))], PriorSpec(image_size=16))


def test_prior_whose_data_disagrees_with_info_json_names_dataset_and_feature(tmp_path: Path) -> None:
    root = write_replay_dataset(tmp_path / "p", episodes=1, steps=3)
    path = sorted((root / "data").rglob("*.parquet"))[0]
    table = pq.read_table(path)
    i = table.schema.get_field_index(S.ACTION)
    short = pa.array([row[:15] for row in table.column(S.ACTION).to_pylist()], pa.list_(pa.float32(), 15))
    pq.write_table(table.set_column(i, pa.field(S.ACTION, short.type), short), path)  # 15-D actions on disk
    assert json.loads((root / "meta" / "info.json").read_text())["features"][S.ACTION]["shape"] == [16]
    with pytest.raises(ValueError, match=r"(?s)prior dataset .*disagrees with its meta/info.json.*action: "):
        load_prior([PriorSource(root=str(root))], PriorSpec(image_size=16))


def test_buffer_refuses_non_finite_episodes() -> None:
    buf = ReplayBuffer(16, {"observation.state": ((3,), np.dtype(np.float32))}, 2)
    obs = {"observation.state": np.zeros((3, 3), np.float32)}
    ok = dict(
        actions=np.zeros((2, 2), np.float32),
        rewards=np.zeros(2, np.float32),
        terminated=np.zeros(2, bool),
        truncated=np.array([False, True]),
    )
    with pytest.raises(ValueError, match="episode rewards holds 1 non-finite"):
        buf.add_episode(obs, **{**ok, "rewards": np.array([0.0, NAN], np.float32)})
    with pytest.raises(ValueError, match="episode actions"):
        buf.add_episode(obs, **{**ok, "actions": np.array([[0.0, INF], [0.0, 0.0]], np.float32)})
    bad_obs = {"observation.state": np.array([[0, 0, 0], [0, NAN, 0], [0, 0, 0]], np.float32)}
    with pytest.raises(ValueError, match=r"episode observations\['observation.state'\]"):
        buf.add_episode(bad_obs, **ok)
    with pytest.raises(ValueError, match="transition rewards"):
        buf.add_transition(
            {"observation.state": np.zeros(3)},
            np.zeros(2),
            NAN,
            {"observation.state": np.zeros(3)},
            False,
            False,
        )
    assert len(buf) == 0  # nothing got in
    buf.add_episode(obs, **ok)
    assert len(buf) == 2


def test_learner_stops_on_a_non_finite_loss_before_saving(tmp_path: Path, monkeypatch) -> None:
    from test_reboot_loop import small_cfg

    from reboot_lerobot.learner.rlpd import RLPDLearner
    from reboot_lerobot.loop.autonomous import RebootTrainer
    from reboot_lerobot.loop.checkpoint import last_checkpoint

    real = RLPDLearner.update

    def nan_update(self, batch):
        info = real(self, batch)
        return {**info, "critic_loss": float("nan")}

    monkeypatch.setattr(RLPDLearner, "update", nan_update)
    out = tmp_path / "run"
    trainer = RebootTrainer(small_cfg("three_prong_pose_a", out, start_steps=15, total_env_steps=45))
    with pytest.raises(
        FloatingPointError, match="critic_loss=nan at update 1: training stopped before anything"
    ):
        trainer.run()
    assert last_checkpoint(out) is None  # nothing with NaN weights was checkpointed
