"""The reward's inputs checked against each other before the robot connects or a dataset is created.

VICE compares live camera frames with the goal images, through a classifier that may come trained: goal images
of another size, or from other cameras, or a classifier trained on either, used to surface one episode into
the run as a shape error inside the first VICE update, and a mistyped `--reward.vice_pretrained` folder as the
Hub's `HFValidationError`. Here each mismatch is one line naming the flag, its value and the fix.
"""

from __future__ import annotations

import re
from pathlib import Path

from reboot_lerobot.data.readable import CONFIG, read_json
from reboot_lerobot.data.schemas import IMAGE_PREFIX
from reboot_lerobot.errors import BadValueError

_REPO_ID = re.compile(r"^[\w.-]+/[\w.-]+$")  # what the Hub could take for a model or dataset name


def _refuse(flag: str, value: object, problem: str, fix: str) -> BadValueError:
    return BadValueError(f"{flag}={value} {problem}; {fix}")


def local_folder(flag: str, value: str, holds: str, fix: str) -> Path | None:
    """The folder `value` names, or None when it can only be a Hub repo id; a path that is not there (and is
    not a repo id) is refused naming the flag."""
    path = Path(value).expanduser()
    if path.is_dir():
        return path
    if _REPO_ID.match(value) and not value.startswith((".", "~")):
        return None
    raise _refuse(flag, value, f"is not a folder here (no such {holds})", fix)


def check_local_paths(cfg) -> None:
    """Every local file or folder a `reboot-train` config names exists (a Hub id is left to the Hub)."""
    lc, reset = cfg.learner, cfg.reset
    if lc.fine_tune_from:
        local_folder("--learner.fine_tune_from", lc.fine_tune_from, "policy folder",
                     "pass an earlier run's <output_dir>/checkpoints/<step>/policy")
    if reset.mode == "policy":
        for name in ("multi_object_policy", "single_object_policy"):
            value = getattr(reset, name)
            if value and not Path(value).expanduser().is_dir():
                raise _refuse(f"--reset.{name}", value, "is not a folder here (no such reset policy)",
                              "pass a reboot-train-reset --output_dir (or its pretrained_model folder)")
    for i, prior in enumerate(cfg.prior):
        if prior.root and not (Path(prior.root).expanduser() / "meta" / "info.json").is_file():
            raise _refuse(
                f"--prior[{i}].root",
                prior.root,
                "is not a LeRobot dataset (no meta/info.json there)",
                "pass the folder that holds meta/ and data/ (a replay or demo dataset root)",
            )
    if cfg.drop_reference and not cfg.is_sim and not Path(cfg.drop_reference).expanduser().is_file():
        raise _refuse("--drop_reference", cfg.drop_reference, "is not a file here",
                      "record it with reboot-calibrate-drop --robot.type=reboot_hand")


def check_before_start(cfg) -> None:
    """All of this module's checks, for a `reboot-train` run (either side of an actor/learner pair)."""
    check_local_paths(cfg)
    if cfg.transport.role != "actor":  # the learner (or a local run) builds the reward; the actor does not
        check_vice_inputs(cfg)


def vice_expects(cfg) -> tuple[str, str, list[str], int] | None:
    """(flag, value, cameras, image size) the VICE classifier reads: a trained one's, else the run's own; None
    for a classifier on the Hub (`from_pretrained` reads and checks it)."""
    from reboot_lerobot.loop.actor import robot_image_size

    flag, value = "--reward.vice_pretrained", cfg.reward.vice_pretrained
    if not value:  # a fresh classifier: the run's cameras at the robot's size
        return (
            "--learner.cameras",
            str(list(cfg.learner.cameras)),
            list(cfg.learner.cameras),
            robot_image_size(cfg),
        )
    fix = (
        "pass a reboot-train-vice output (<output_dir>/pretrained_model, with config.json and "
        "model.safetensors)"
    )
    folder = local_folder(flag, value, "classifier folder", fix)
    if folder is None:
        return None
    if not (folder / CONFIG).is_file():
        inner = folder / "pretrained_model"
        raise _refuse(
            flag, value, "holds no config.json", f"pass {inner}" if (inner / CONFIG).is_file() else fix
        )
    conf = read_json(folder / CONFIG, "retrain it with reboot-train-vice, or restore it from a copy")
    feats = {k: v for k, v in (conf.get("input_features") or {}).items() if k.startswith(IMAGE_PREFIX)}
    if feats:
        cameras = [k[len(IMAGE_PREFIX):] for k in feats]
        size = int(next(iter(feats.values()))["shape"][-1])
    else:
        cameras, size = list(conf.get("cameras", [])), int(conf.get("image_size", 0))
    return flag, value, cameras, size


def robot_cameras(cfg) -> list[str]:
    from reboot_lerobot.hand.features import CAMERAS

    cams = getattr(cfg.robot, "cameras", None)
    return sorted(cams) if isinstance(cams, dict) and cams else list(CAMERAS)


def check_vice_inputs(cfg) -> None:
    """Refuse a goal set, classifier and robot that VICE cannot put together (`BadValueError`, one line)."""
    from reboot_lerobot.loop.actor import robot_image_size

    rc = cfg.reward
    if rc.type != "vice":
        return
    size = robot_image_size(cfg)
    expects = vice_expects(cfg)
    if expects is None:
        return
    flag, value, cameras, vice_size = expects
    if flag == "--reward.vice_pretrained":
        if vice_size != size:
            raise _refuse(
                flag,
                value,
                f"was trained on {vice_size} px images and --robot.image_size={size}",
                f"pass --robot.image_size={vice_size}, or retrain it (reboot-train-vice) on {size} px "
                f"goal images",
            )
        unseen = sorted(set(cameras) - set(robot_cameras(cfg)))
        if unseen:
            raise _refuse(
                flag,
                value,
                f"reads cameras {unseen} the robot does not have ({robot_cameras(cfg)})",
                "retrain it on the robot's cameras (reboot-train-vice --cameras)",
            )
    goal_flag, goal_value, features = _goal_features(rc)
    have = sorted(k[len(IMAGE_PREFIX):] for k in features if k.startswith(IMAGE_PREFIX))
    missing = [c for c in cameras if IMAGE_PREFIX + c not in features]
    if missing:
        fix = (f"pass {flag} trained on the goal set's cameras" if flag == "--reward.vice_pretrained"
               else f"pass --learner.cameras={have}")
        raise _refuse(
            goal_flag,
            goal_value,
            f"has no goal images from cameras {missing} ({flag}={value} reads "
            f"{cameras}; the goal set has {have})",
            f"{fix}, or collect goals with those cameras",
        )
    for cam in cameras:
        shape = [int(s) for s in features[IMAGE_PREFIX + cam]["shape"]]
        if shape[:2] != [size, size]:
            raise _refuse(
                goal_flag,
                goal_value,
                f"holds {shape[0]}x{shape[1]} px goal images ({cam}) and --robot.image_size={size}",
                f"collect the goals again at {size} px "
                f"(reboot-collect-goals --robot.image_size={size}), or pass --robot.image_size={shape[0]}",
            )


def _goal_features(rc) -> tuple[str, str, dict]:
    """The goal set's flag, value and LeRobot features (a local folder checked here, a Hub one resolved)."""
    if rc.goal_root:
        root = Path(rc.goal_root).expanduser()
        flag, value = "--reward.goal_root", rc.goal_root
        if not (root / "meta" / "info.json").is_file():
            raise _refuse(flag, value, "is not a goal-image dataset (no meta/info.json there)",
                          "pass the --root of a reboot-collect-goals run")
    else:
        from reboot_lerobot.data.reader import DatasetSource, resolve_root

        flag, value = "--reward.goal_repo_id", rc.goal_repo_id
        root = resolve_root(DatasetSource(repo_id=rc.goal_repo_id, revision=rc.goal_revision))
    info = read_json(root / "meta" / "info.json", "collect the goals again (reboot-collect-goals)")
    return flag, value, info.get("features", {})
