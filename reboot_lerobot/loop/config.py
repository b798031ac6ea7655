"""Configuration of `reboot-train`, the autonomous REBOOT loop (the paper's Algorithm 1), as draccus
dataclasses.

Defaults follow the paper's appendix (UTD 4 and batch 256: RLPDConfig's own defaults, nested as `policy`;
50/50 prior/online, VICE batch 256 + 256, one VICE step per episode, evaluation every 12000 steps); the CPU
experiments shrink only the budgets.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from lerobot.robots import RobotConfig
from lerobot_policy_rlpd import RLPDConfig

from reboot_lerobot.checks import check_fields, check_robot_fields, finite, require
from reboot_lerobot.hand.features import CAMERAS
from reboot_lerobot.learner.prior_config import PRIOR_REWARDS, PriorSourceConfig  # noqa: F401  (part of this config)
from reboot_lerobot.sim.config_reboot_hand_sim import RebootHandSimConfig
from reboot_lerobot.tasks import TASKS

REWARD_TYPES = ("vice", "ground_truth")
RESET_MODES = ("policy", "scripted", "oracle")


@dataclass
class ResetConfig:
    # policy: the behaviour-cloned 80/20 mixture; scripted: the sim pick-up expert; oracle: the simulator puts
    # the object in the palm (sim only, for CPU experiments that study the in-hand learner alone).
    mode: str = "policy"
    multi_object_policy: str | None = None  # pretrained_model folder of the all-objects reset policy
    single_object_policy: str | None = None  # ... of the current-object reset policy
    p_multi: float = 0.8
    max_attempts: int = 5
    max_steps: int = 150
    # Give up (with an error naming the fix) after this many resets in a row failed every attempt.
    max_consecutive_failures: int = 20

    def __post_init__(self) -> None:
        if self.mode not in RESET_MODES:
            raise ValueError(f"reset.mode={self.mode!r}: choose one of {RESET_MODES}")
        require(0.0 <= self.p_multi <= 1.0, "reset.p_multi", self.p_multi, "in [0, 1]")
        for name in ("max_attempts", "max_steps", "max_consecutive_failures"):
            require(getattr(self, name) >= 1, f"reset.{name}", getattr(self, name), ">= 1")
        if self.mode == "policy" and self.multi_object_policy is None:
            raise ValueError(
                "reset.mode=policy needs reset.multi_object_policy (a reboot-train-reset output); "
                "or use reset.mode=scripted / oracle in sim"
            )


@dataclass
class RewardConfig:
    # vice: the goal-image classifier, updated once per episode (the paper); ground_truth: the simulator's
    # reward from the object state (sim only; the state-based CPU experiments).
    type: str = "vice"
    goal_repo_id: str | None = None
    goal_root: str | None = None
    goal_revision: str | None = None  # a Hub branch, tag or commit of goal_repo_id (None: the `v3.0` tag)
    vice_pretrained: str | None = None  # start from a trained classifier (a reboot-train-vice output)
    vice_batch_size: int = 256  # goals per VICE step; as many replay samples (paper: 256 + 256)
    vice_updates_per_episode: int = 1
    # The learner counts VICE rewards log p(goal | o) no lower than this (p = 4.5e-5 at -10): a drop, valued
    # as an absorbing state paying less than any held object (docs/training.md, "Drops"), needs a finite bound
    # to sit under; live, relabelled and frozen (other-object) rewards are all clipped up to it.
    vice_reward_floor: float = -10.0
    # Score each stored frame once per classifier step and reuse it until the next (exact: the classifier only
    # changes once per episode); false sends every relabelled row of every update through the classifier.
    vice_score_cache: bool = True

    def __post_init__(self) -> None:
        require(finite(self.vice_reward_floor), "reward.vice_reward_floor", self.vice_reward_floor, "finite")
        require(self.vice_batch_size >= 1, "reward.vice_batch_size", self.vice_batch_size, ">= 1")
        require(self.vice_updates_per_episode >= 0, "reward.vice_updates_per_episode",
                self.vice_updates_per_episode, ">= 0")
        if self.vice_reward_floor >= 0:
            raise ValueError(f"reward.vice_reward_floor={self.vice_reward_floor} must be < 0 (log p <= 0)")
        if self.type not in REWARD_TYPES:
            raise ValueError(f"reward.type={self.type!r}: choose one of {REWARD_TYPES}")
        if self.type == "vice" and self.goal_repo_id is None and self.goal_root is None:
            raise ValueError(
                "reward.type=vice needs the goal-image dataset: reward.goal_root or reward.goal_repo_id "
                "(a reboot-collect-goals output)"
            )


@dataclass
class LearnerConfig:
    """What the in-hand policy sees and how its batches are drawn. The networks and the update (UTD, batch size,
    discount, encoder, compile, device, ...) are `RebootTrainConfig.policy`, RLPD's own config."""  # noqa: E501

    use_images: bool = True
    cameras: list[str] = field(default_factory=lambda: list(CAMERAS))
    use_object_state: bool = False  # privileged object pose (sim only): the state-based CPU experiments
    prior_fraction: float = 0.5
    # Fine-tune the actor and critics of an earlier run instead of initialising the buffer (the paper's
    # transfer-learning ablation): path to that run's checkpoints/<step>/policy folder.
    fine_tune_from: str | None = None
    # The policy's control authority. None: its action is the 16 absolute finger-joint targets. A value in
    # rad: relative control, each action moves every joint's target at most this far from the joint's present
    # position (a zero action holds the fingers where they are), so that exploration noise jitters the fingers
    # instead of scrambling them. The replay stores these offsets (action names `<joint>.pos.delta`); a prior
    # must have been recorded with the same kind of action.
    joint_step_rad: float | None = None

    def __post_init__(self) -> None:
        # Checked when the command line is parsed, before a robot connects, a port opens or a prior loads (the
        # update's settings are checked by `policy`, RLPDConfig.__post_init__).
        require(finite(self.prior_fraction) and 0.0 <= self.prior_fraction <= 1.0, "learner.prior_fraction",
                self.prior_fraction, "in [0, 1] (the prior share of every batch)")
        if self.joint_step_rad is not None:
            require(
                finite(self.joint_step_rad) and 0.0 < self.joint_step_rad <= 2.0,
                "learner.joint_step_rad",
                self.joint_step_rad,
                "in (0, 2] rad (or None: absolute joint targets)",
            )
        if self.use_images:
            require(
                len(self.cameras) >= 1, "learner.cameras", self.cameras, "at least one camera with use_images"
            )


TRANSPORT_ROLES = ("local", "actor", "learner")


@dataclass
class TransportConfig:
    """Where the learner runs. `local`: one process. `learner` / `actor`: two processes or machines over LeRobot's
    gRPC transport; start the learner first (it listens on `port`), then the actor on the robot (`host` = the
    learner's address). Both take the same config otherwise."""  # noqa: E501

    role: str = "local"
    # The learner listens on this address only (default: this machine; the learner's LAN address to serve an
    # actor elsewhere, 0.0.0.0 for every interface); the actor connects to it.
    host: str = "127.0.0.1"
    port: int = 50051
    # The shared secret is read from $REBOOT_TRANSPORT_TOKEN, or from this file when set (docs/training.md).
    token_file: str | None = None
    push_every_s: float = 2.0  # how often the learner streams new weights to the actor
    timeout_s: float = 600.0  # the learner gives up when no episode arrives for this long
    # The learner drops an episode stream that sends nothing for idle_timeout_s, or takes over
    # message_timeout_s for one episode (a silent or half-open peer); the actor then sends the episode again.
    idle_timeout_s: float = 30.0
    message_timeout_s: float = 120.0

    def __post_init__(self) -> None:
        if self.role not in TRANSPORT_ROLES:
            raise ValueError(f"transport.role={self.role!r}: choose one of {TRANSPORT_ROLES}")
        require(bool(self.host), "transport.host", self.host, "an address (127.0.0.1, the learner's address)")
        require(1 <= self.port <= 65535, "transport.port", self.port, "in [1, 65535]")
        require(
            finite(self.push_every_s) and self.push_every_s > 0,
            "transport.push_every_s",
            self.push_every_s,
            "> 0 seconds",
        )
        require(
            finite(self.timeout_s) and self.timeout_s > 0,
            "transport.timeout_s",
            self.timeout_s,
            "> 0 seconds",
        )
        for name in ("idle_timeout_s", "message_timeout_s"):
            value = getattr(self, name)
            require(finite(value) and value > 0, f"transport.{name}", value, "> 0 seconds")


@dataclass
class RebootTrainConfig:
    task: str = "three_prong_pose_b"
    robot: RobotConfig = field(default_factory=lambda: RebootHandSimConfig(image_size=64, start="palm"))
    output_dir: str = "outputs/train/reboot"
    replay_repo_id: str | None = None  # default: local/reboot_replay_<task>
    prior: list[PriorSourceConfig] = field(default_factory=list)
    reward: RewardConfig = field(default_factory=RewardConfig)
    reset: ResetConfig = field(default_factory=lambda: ResetConfig(mode="oracle"))
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    # RLPD's config, nested as lerobot-train nests `policy` (--policy.utd_ratio=..., --policy.device=cuda).
    # The loop fills the input/output features and action bounds, and sets backup_entropy (false with VICE),
    # reward_floor (the reward's) and push_to_hub (false) whatever is given here, logging each value it
    # replaces.
    policy: RLPDConfig = field(default_factory=RLPDConfig)
    transport: TransportConfig = field(default_factory=TransportConfig)
    total_env_steps: int = 100_000
    episode_steps: int = 50  # in-hand episode length at 10 Hz
    start_steps: int = 1_000  # uniformly random joint targets before the policy acts and learning starts
    eval_every: int = 12_000  # the paper evaluates every 12000 steps
    eval_episodes: int = 10
    checkpoint_every_episodes: int = 20
    keep_checkpoints: int = 2
    resume: bool = False
    seed: int = 0
    freeze_at_end: bool = True
    tensorboard: bool = True
    wandb_project: str | None = None
    # Pace the loop at the robot's rate (10 Hz); off in sim, where the simulator steps as fast as it can.
    realtime: bool | None = None
    # None: torch's default (all cores); 1 is faster on a busy shared CPU. Applied by the entry points
    # (`reboot-train`, the experiment harness: `learner.machine_tuning.tune_for_training`), not by the
    # trainer.
    torch_threads: int | None = None
    # Whether a background thread writes the replay dataset, so that the loop never waits for LeRobot's
    # episode saving (PNG encoding, parquet, statistics). False saves each episode in the loop: faster where
    # every core already runs a training process. None: true, except in the experiments' one-run-per-core
    # schedule (docs/rlpd.md).
    write_in_background: bool | None = None
    # The real hand sees a drop through its palm camera: the empty-palm reference from reboot-calibrate-drop
    # (an .npz). The simulator reports drops itself and ignores it.
    drop_reference: str | None = None
    # Reopening a replay dataset with damage a kill cannot explain stops with the list of damaged files; true
    # moves them to <output_dir>/replay.quarantine/ (nothing is deleted) and keeps every intact episode
    # (docs/datasets.md).
    quarantine_damaged: bool = False

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"task={self.task!r}: choose one of {TASKS}")
        for name in (
            "total_env_steps",
            "episode_steps",
            "eval_every",
            "eval_episodes",
            "checkpoint_every_episodes",
            "keep_checkpoints",
        ):
            require(getattr(self, name) >= 1, name, getattr(self, name), ">= 1")
        require(self.start_steps >= 0, "start_steps", self.start_steps, ">= 0")
        check_fields(self, seed=">=0")
        check_robot_fields(self.robot)
        if self.torch_threads is not None:
            require(
                self.torch_threads >= 1,
                "torch_threads",
                self.torch_threads,
                ">= 1 (or None: torch's default)",
            )
        if not self.is_sim and self.transport.role != "learner" and self.drop_reference is None:
            raise ValueError(
                "the real hand needs --drop_reference=<file>.npz to see drops through its palm camera; "
                "record it once with reboot-calibrate-drop --robot.type=reboot_hand ..."
            )
        if not self.learner.use_images and not self.learner.use_object_state:
            # joints + wrist alone cannot see the object: say so rather than train a blind policy.
            raise ValueError(
                "the policy sees neither images nor the object state; set learner.use_images=true "
                "or (sim) learner.use_object_state=true"
            )

    @property
    def out(self) -> Path:
        return Path(self.output_dir)

    @property
    def replay_id(self) -> str:
        return self.replay_repo_id or f"local/reboot_replay_{self.task}"

    @property
    def is_sim(self) -> bool:
        return self.robot.type == "reboot_hand_sim"
