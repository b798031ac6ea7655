"""Drop detection on the real hand from its own palm camera: the palm looks as it does with no object on it.

The simulator knows when the object leaves the hand; the real hand does not, yet a drop must end the episode
and be valued as a failure (docs/training.md). The palm camera looks up through the palm, so while the object
rests there it fills much of the view, and once it falls the view returns to what an empty palm shows (the
fingers included). `reboot-calibrate-drop` records both views once per hand and camera set-up: empty-palm
frames while the fingers move through random targets, then frames with the object, and keeps the midpoint
between the two as the threshold.

A frame is compared at 16 x 16 grey levels, each image normalised to zero mean and unit spread so that
exposure drifts do not count; its distance is the mean absolute difference to the nearest empty-palm
reference. A drop is declared after `consecutive` frames in a row closer than the threshold (one frame of a
finger crossing the view is not a drop). The reference file is plain arrays (`.npz`, loaded without pickle).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

GRID = 16  # frames are compared at GRID x GRID grey levels
PALM_CAMERA = "palm"


def palm_signature(frame: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> (GRID, GRID) float32, zero mean, unit standard deviation."""
    img = np.asarray(frame)
    if img.ndim != 3 or img.shape[-1] != 3:
        raise ValueError(f"palm frame has shape {img.shape}; expected (H, W, 3) RGB")
    h, w = img.shape[:2]
    if h < GRID or w < GRID:
        raise ValueError(f"palm frame {h}x{w} is smaller than {GRID}x{GRID}")
    grey = img[: h - h % GRID, : w - w % GRID].astype(np.float32).mean(axis=-1)
    small = grey.reshape(GRID, grey.shape[0] // GRID, GRID, grey.shape[1] // GRID).mean(axis=(1, 3))
    return ((small - small.mean()) / (small.std() + 1e-3)).astype(np.float32)


class PalmDropDetector:
    """`dropped(frame)` is True once the palm camera has looked empty for `consecutive` frames in a row."""

    def __init__(self, empty_signatures: np.ndarray, threshold: float, consecutive: int = 2):
        empty = np.asarray(empty_signatures, dtype=np.float32)
        if empty.ndim != 3 or empty.shape[1:] != (GRID, GRID) or len(empty) == 0:
            raise ValueError(
                f"empty-palm references have shape {empty.shape}; expected (N, {GRID}, {GRID}), N >= 1"
            )
        if not np.isfinite(threshold) or threshold <= 0:
            raise ValueError(f"drop threshold={threshold} must be a positive finite distance")
        if consecutive < 1:
            raise ValueError(f"consecutive={consecutive} must be >= 1")
        self.empty, self.threshold, self.consecutive = empty, float(threshold), int(consecutive)
        self._streak = 0

    # ---- calibration ---------------------------------------------------------------------------------------
    @classmethod
    def calibrate(cls, empty_frames: Sequence[np.ndarray], object_frames: Sequence[np.ndarray],
                  consecutive: int = 2) -> PalmDropDetector:
        """Threshold midway between how far an empty frame is from the other empty references (leave one out)
        and how close a frame with the object ever gets to them; refuses a camera that cannot tell the two
        apart."""
        if len(empty_frames) < 3 or len(object_frames) < 1:
            raise ValueError(f"calibration needs >= 3 empty-palm frames and >= 1 frame with the object; got "
                             f"{len(empty_frames)} and {len(object_frames)}")
        empty = np.stack([palm_signature(f) for f in empty_frames])
        holds = np.stack([palm_signature(f) for f in object_frames])
        d = np.abs(empty[:, None] - empty[None]).mean(axis=(2, 3))
        np.fill_diagonal(d, np.inf)
        empty_spread = float(d.min(axis=1).max())
        object_gap = float(np.abs(holds[:, None] - empty[None]).mean(axis=(2, 3)).min())
        if object_gap <= empty_spread:
            raise ValueError(
                "the palm camera cannot tell an empty palm from one holding the object (closest object "
                "frame "
                f"{object_gap:.3f} <= empty-palm spread {empty_spread:.3f}); record more empty-palm frames "
                "over the "
                f"finger motions the policy makes, or check the camera's view and lighting"
            )
        return cls(empty, 0.5 * (empty_spread + object_gap), consecutive)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as f:
            np.savez(f, empty=self.empty, threshold=np.float32(self.threshold),
                     consecutive=np.int64(self.consecutive), grid=np.int64(GRID))
        return path

    @classmethod
    def load(cls, path: str | Path) -> PalmDropDetector:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"drop reference {path} not found; record it with reboot-calibrate-drop")
        with np.load(path, allow_pickle=False) as z:
            missing = {"empty", "threshold", "consecutive", "grid"} - set(z.files)
            if missing:
                raise ValueError(f"{path} is not a drop reference (missing {sorted(missing)})")
            if int(z["grid"]) != GRID:
                raise ValueError(
                    f"{path} was recorded at {int(z['grid'])} px signatures, this version uses {GRID}; "
                    f"record it again with reboot-calibrate-drop"
                )
            return cls(z["empty"], float(z["threshold"]), int(z["consecutive"]))

    # ---- use -----------------------------------------------------------------------------------------------
    def distance(self, frame: np.ndarray) -> float:
        """Mean absolute difference to the nearest empty-palm reference (small: the palm looks empty)."""
        return float(np.abs(self.empty - palm_signature(frame)[None]).mean(axis=(1, 2)).min())

    def reset(self) -> None:
        """Call at the start of each in-hand episode (the reset has just put the object in the palm)."""
        self._streak = 0

    def dropped(self, frame: np.ndarray) -> bool:
        self._streak = self._streak + 1 if self.distance(frame) < self.threshold else 0
        return self._streak >= self.consecutive


def record_drop_reference(
    robot,
    prompt: Callable[[str], str] = input,
    frames: int = 40,
    random_scale: float = 0.15,
    rng: np.random.Generator | None = None,
    consecutive: int = 2,
    on_remove: Callable[[], None] | None = None,
    on_place: Callable[[], None] | None = None,
) -> PalmDropDetector:
    """Calibrate on a connected hand in its in-hand pose: `frames` palm frames with the palm empty, then as
    many with the object on it, the fingers moving through random targets around where they are (the wrist
    holds).

    `on_remove` / `on_place` replace the operator's prompts (the sim twin moves the object itself)."""
    from reboot_lerobot.hand.features import ACTION_KEYS, JOINT_KEYS, WRIST_KEYS

    rng = rng or np.random.default_rng(0)

    def capture() -> list[np.ndarray]:
        obs = robot.get_observation()
        home = np.array([obs[k] for k in JOINT_KEYS])
        wrist = [obs[k] for k in WRIST_KEYS]
        out = []
        for _ in range(frames):
            joints = home + rng.uniform(-random_scale, random_scale, size=len(JOINT_KEYS))
            robot.send_action(dict(zip(ACTION_KEYS, [*map(float, joints), *map(float, wrist)], strict=True)))
            out.append(np.asarray(robot.get_observation()[PALM_CAMERA]))
        robot.send_action(dict(zip(ACTION_KEYS, [*map(float, home), *map(float, wrist)], strict=True)))
        return out

    (on_remove or (lambda: prompt("Hand in the in-hand pose, palm up and EMPTY. Press Enter to record. ")))()
    empty = capture()
    (on_place or (lambda: prompt("Now put the object in the palm. Press Enter to record. ")))()
    holding = capture()
    return PalmDropDetector.calibrate(empty, holding, consecutive)


__all__ = ["PALM_CAMERA", "PalmDropDetector", "palm_signature", "record_drop_reference"]
