"""`HandSimulator`: the MuJoCo twin of the REBOOT hand (physics, wrist controller, cameras, phase set-ups).

World frame: x from the robot **to the wall**, y to the robot's left, z up; table top at z = 0 (see
`model.py`). One `step()` is one 10 Hz control step = 50 physics steps of 2 ms. (Importing any
`reboot_lerobot.*` module runs `reboot_lerobot/__init__.py` first, which sets the headless GL defaults before
mujoco loads.)
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

import mujoco
import numpy as np

from reboot_lerobot.hand.constants import (  # noqa: F401  (re-exported: the sim shares the hand's limits)
    CONTROL_HZ,
    JOINT_LOWER,
    JOINT_UPPER,
    WRIST_LOWER,
    WRIST_READY,
    WRIST_UPPER,
)
from reboot_lerobot.hand.features import FINGER_JOINTS, NUM_JOINTS
from reboot_lerobot.sim.model import PALM_HALF, build_model
from reboot_lerobot.sim.objects import OBJECTS, object_spec
from reboot_lerobot.tasks import DROP_DISTANCE

__all__ = [
    "OBJECTS", "HandSimulator", "JOINT_LOWER", "JOINT_UPPER", "WRIST_LOWER", "WRIST_UPPER", "WRIST_READY",
    "PALM_UP", "PALM_DOWN", "TABLE_CENTRE",
]

TIMESTEP = 0.002
SUBSTEPS = 50

WRIST_RAISED = np.array([-0.02, 0.0, 0.22])  # palm down, start of the reset phase
WRIST_MAX_SPEED = 0.30  # m/s, the arm's Cartesian speed limit
TABLE_CENTRE = np.array([0.0, 0.0, 0.0])
TABLE_SPAWN_RADIUS = 0.15  # objects spawn within this distance of the table centre (m)
PALM_UP = np.array([1.0, 0.0, 0.0, 0.0])  # hand frame = world frame: palm face up, fingers to the wall
PALM_DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # 180 deg about x: palm face down, fingers still to the wall

# Finger postures (rad, FINGER_JOINTS order).
OPEN = np.zeros(NUM_JOINTS)
# Rest pose for the in-hand phase: fingers slightly raised so they cradle the object.
CRADLE = np.array([0.0, 0.35, 0.35, 0.2] * 3 + [0.35, 0.0, 0.3, 0.2])
# Loose fist: every digit curled under the palm (the hand-over's hold). Measured over PIP 1.0-1.75 x DIP
# 0.7-1.3: this one kept the most objects through the roll (a tighter fist squeezes flat objects out).
FIST = np.array([0.0, 1.57, 1.3, 0.7] * 3 + [1.57, 0.0, 1.3, 0.7])
_FLEX_DISTAL = np.array([2, 3, 6, 7, 10, 11, 14, 15])  # PIP and DIP of every digit

# Where reset_in_palm puts the object (m, hand x, from the palm centre toward the fingers): in the distal half
# of the palm, its legs over the finger roots, where the fingers can reach it (at the palm centre they never
# touched it).
IN_PALM_REST_X = 0.04

HELD_DISTANCE = 0.12  # a lifted object within this distance of the palm centre is held (m)


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


class HandSimulator:
    """The simulated hand, one object, a table and two cameras (overhead: fixed, palm: on the hand).

    Renderers are created lazily, one per calling thread (EGL contexts are bound to their thread), and render
    into preallocated buffers with shadows off. `render=False` never creates one.
    """

    def __init__(
        self,
        object_name: str = "three_prong",
        image_size: int = 128,
        cameras: tuple[str, ...] = ("overhead", "palm"),
        render: bool = True,
        seed: int | None = None,
    ):
        if object_name not in OBJECTS:
            raise ValueError(f"object_name={object_name!r} is unknown; choose one of {OBJECTS}")
        if not 8 <= int(image_size) <= 480:
            raise ValueError(f"image_size={image_size} must be within 8..480 pixels")
        for cam in cameras:
            if cam not in ("overhead", "palm"):
                raise ValueError(f"camera {cam!r} is unknown; the cameras are 'overhead' and 'palm'")
        self.object_name = object_name
        self.spec = object_spec(object_name)
        self.image_size = int(image_size)
        self.cameras = tuple(cameras)
        self.render_enabled = bool(render)
        self.rng = np.random.default_rng(seed)
        self.model = build_model(object_name)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._act_qpos = np.array([m.joint(j).qposadr[0] for j in FINGER_JOINTS])
        self._act_dof = np.array([m.joint(j).dofadr[0] for j in FINGER_JOINTS])
        self._hand_qpos = m.joint("hand_free").qposadr[0]
        self._hand_dof = m.joint("hand_free").dofadr[0]
        self._obj_qpos = m.joint("object_free").qposadr[0]
        self._obj_dof = m.joint("object_free").dofadr[0]
        self._hand_body = m.body("hand").id
        self._obj_body = m.body("object").id
        self._mocap = m.body("wrist_mocap").mocapid[0]
        self._palm_site = m.site("palm_centre").id
        self._table_geom = m.geom("table").id
        self._obj_geoms = {i for i in range(m.ngeom) if m.geom_bodyid[i] == self._obj_body}
        self._hand_bodies = {i for i in range(m.nbody) if m.body_rootid[i] == self._hand_body}
        self._wrist_target = WRIST_READY.copy()
        self._renderers: dict[int, mujoco.Renderer] = {}
        self._buffers: dict[int, dict[str, np.ndarray]] = {}
        self.reset_in_palm(self.rng)

    # ------------------------------------------------------------------ set-ups
    def _place(self, wrist: np.ndarray, quat: np.ndarray, joints: np.ndarray, obj_pos, obj_quat) -> None:
        mujoco.mj_resetData(self.model, self.data)
        d = self.data
        d.qpos[self._hand_qpos : self._hand_qpos + 3] = wrist
        d.qpos[self._hand_qpos + 3 : self._hand_qpos + 7] = quat
        d.mocap_pos[self._mocap] = wrist
        d.mocap_quat[self._mocap] = quat
        d.qpos[self._act_qpos] = joints
        d.ctrl[:] = joints
        d.qpos[self._obj_qpos : self._obj_qpos + 3] = obj_pos
        d.qpos[self._obj_qpos + 3 : self._obj_qpos + 7] = obj_quat
        self._wrist_target = np.array(wrist, dtype=np.float64)
        mujoco.mj_forward(self.model, self.data)

    def _lift_clear(self, step: float = 0.002, max_lift: float = 0.06) -> None:
        """Raise the object until it penetrates nothing (a large initial penetration would fling it)."""
        d = self.data
        for _ in range(int(max_lift / step)):
            deep = any(d.contact[i].dist < -5e-4 and ({int(d.contact[i].geom1), int(d.contact[i].geom2)}
                                                      & self._obj_geoms) for i in range(d.ncon))
            if not deep:
                return
            d.qpos[self._obj_qpos + 2] += step
            mujoco.mj_forward(self.model, self.data)

    def _settle(self, seconds: float) -> None:
        mujoco.mj_step(self.model, self.data, nstep=int(round(seconds / TIMESTEP)))

    def reset_in_palm(self, rng: np.random.Generator | None = None, yaw: float | None = None,
                      x_offset: float = 0.0) -> None:
        """In-hand start: palm up at WRIST_READY, the object resting in the palm (IN_PALM_REST_X toward the
        fingers, plus `x_offset` m) at `yaw` (rad; None: a random one). The goal collector passes the goal
        yaw: this put-down (fingers open, lifted clear, settled, cradled) is the gentle one, where rotating a
        resting object flings it.
        """
        rng = self.rng if rng is None else rng
        yaw = rng.uniform(-math.pi, math.pi) if yaw is None else float(yaw)
        if not (math.isfinite(x_offset) and abs(x_offset) <= PALM_HALF[0]):
            raise ValueError(
                f"x_offset={x_offset} must be finite and within the palm (|x| <= {PALM_HALF[0]} m)"
            )
        xy = rng.uniform(-0.008, 0.008, size=2)
        palm_top = WRIST_READY[2] + PALM_HALF[2]
        pos = np.array([WRIST_READY[0] + IN_PALM_REST_X + x_offset + xy[0], WRIST_READY[1] + xy[1],
                        palm_top + self.spec.bottom + 0.001])
        # Fingers open while the object is put down (no finger can start inside it), then closed to the
        # cradle.
        self._place(WRIST_READY, PALM_UP, OPEN, pos, _yaw_quat(yaw))
        self._lift_clear()
        self._settle(0.2)
        self.data.ctrl[:] = CRADLE
        self._settle(0.3)

    def reset_on_table(self, rng: np.random.Generator | None = None, min_radius: float = 0.0,
                       max_radius: float = TABLE_SPAWN_RADIUS) -> None:
        """Reset start: the object anywhere on the table (uniform over a disc, or an annulus between the
        radii, around the table centre) at a random yaw; the hand raised, palm down, open."""
        rng = self.rng if rng is None else rng
        if not 0.0 <= min_radius <= max_radius <= TABLE_SPAWN_RADIUS:
            raise ValueError(f"need 0 <= min_radius <= max_radius <= {TABLE_SPAWN_RADIUS}; "
                             f"got {min_radius}, {max_radius}")
        r = math.sqrt(rng.uniform(min_radius**2, max_radius**2))
        phi = rng.uniform(-math.pi, math.pi)
        xy = TABLE_CENTRE[:2] + r * np.array([math.cos(phi), math.sin(phi)])
        yaw = rng.uniform(-math.pi, math.pi)
        pos = np.array([xy[0], xy[1], self.spec.bottom + 0.001])
        self._place(WRIST_RAISED, PALM_DOWN, OPEN, pos, _yaw_quat(yaw))
        self._lift_clear()
        self._settle(0.3)

    def place_object(self, pos: np.ndarray, quat_wxyz: np.ndarray) -> None:
        """Put the object at a pose (zero velocity); for goal collection and tests."""
        d = self.data
        d.qpos[self._obj_qpos : self._obj_qpos + 3] = pos
        d.qpos[self._obj_qpos + 3 : self._obj_qpos + 7] = np.asarray(quat_wxyz) / np.linalg.norm(quat_wxyz)
        d.qvel[self._obj_dof : self._obj_dof + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------ control
    def set_joint_targets(self, q16: np.ndarray) -> np.ndarray:
        """Absolute joint targets (rad, FINGER_JOINTS order), clipped to the joint ranges; returns the
        clipped."""
        q = np.asarray(q16, dtype=np.float64).reshape(-1)
        if q.shape[0] != NUM_JOINTS:
            raise ValueError(
                f"joint targets have {q.shape[0]} values; the hand has {NUM_JOINTS} ({FINGER_JOINTS})"
            )
        if not np.all(np.isfinite(q)):
            raise ValueError("joint targets contain NaN or inf; pass finite radians")
        q = np.clip(q, JOINT_LOWER, JOINT_UPPER)
        self.data.ctrl[:] = q
        return q

    def set_wrist_target(self, xyz: np.ndarray) -> np.ndarray:
        """Commanded end-effector position (m, world), clipped to the workspace; reached at
        WRIST_MAX_SPEED."""
        p = np.asarray(xyz, dtype=np.float64).reshape(-1)
        if p.shape[0] != 3 or not np.all(np.isfinite(p)):
            raise ValueError(f"wrist target must be 3 finite numbers (x, y, z in metres), got {xyz!r}")
        self._wrist_target = np.clip(p, WRIST_LOWER, WRIST_UPPER)
        return self._wrist_target.copy()

    def set_wrist_orientation(self, quat_wxyz: np.ndarray) -> None:
        """Set the wrist orientation (fixed per phase by the set-up; not part of any action space)."""
        q = np.asarray(quat_wxyz, dtype=np.float64)
        self.data.mocap_quat[self._mocap] = q / np.linalg.norm(q)

    def step(self) -> None:
        """One 10 Hz control step: 50 x 2 ms physics steps, the wrist moving toward its target."""
        d = self.data
        err = self._wrist_target - d.mocap_pos[self._mocap]
        if np.max(np.abs(err)) < 1e-9:
            mujoco.mj_step(self.model, self.data, nstep=SUBSTEPS)
            return
        max_step = WRIST_MAX_SPEED * TIMESTEP
        for _ in range(SUBSTEPS):
            err = self._wrist_target - d.mocap_pos[self._mocap]
            n = float(np.linalg.norm(err))
            if n > 1e-9:
                d.mocap_pos[self._mocap] += err * min(1.0, max_step / n)
            mujoco.mj_step(self.model, self.data)

    # ------------------------------------------------------------------ state
    def joint_positions(self) -> np.ndarray:
        return self.data.qpos[self._act_qpos].copy()

    def joint_velocities(self) -> np.ndarray:
        return self.data.qvel[self._act_dof].copy()

    def wrist_position(self) -> np.ndarray:
        """Measured end-effector position (the palm centre, as the arm reports it)."""
        return self.data.xpos[self._hand_body].copy()

    def wrist_target(self) -> np.ndarray:
        return self._wrist_target.copy()

    def agent_pos(self) -> np.ndarray:
        """observation.state: 16 joint positions then wrist xyz, float32."""
        return np.concatenate([self.joint_positions(), self.wrist_position()]).astype(np.float32)

    def object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        q = self.data.qpos
        return q[self._obj_qpos : self._obj_qpos + 3].copy(), q[
            self._obj_qpos + 3 : self._obj_qpos + 7
        ].copy()

    def object_state(self) -> np.ndarray:
        """(13,) float32: position, quaternion wxyz, linear velocity, angular velocity (world frame)."""
        pos, quat = self.object_pose()
        v = self.data.qvel[self._obj_dof : self._obj_dof + 6]  # free joint: linear (world), angular (local)
        rot = self.data.xmat[self._obj_body].reshape(3, 3)
        return np.concatenate([pos, quat, v[:3], rot @ v[3:]]).astype(np.float32)

    def palm_centre(self) -> np.ndarray:
        return self.data.site_xpos[self._palm_site].copy()

    def object_dropped(self) -> bool:
        """The object is no longer at the hand: its centre is farther than DROP_DISTANCE from the palm
        centre."""
        pos, _ = self.object_pose()
        return bool(np.linalg.norm(pos - self.palm_centre()) > DROP_DISTANCE)

    def object_on_table(self) -> bool:
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            pair = {int(c.geom1), int(c.geom2)}
            if self._table_geom in pair and pair & self._obj_geoms:
                return True
        return False

    def hand_contacts(self) -> int:
        """Number of contacts between the object and the hand."""
        d, m = self.data, self.model
        n = 0
        for i in range(d.ncon):
            c = d.contact[i]
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            if (b1 == self._obj_body and b2 in self._hand_bodies) or (
                b2 == self._obj_body and b1 in self._hand_bodies
            ):
                n += 1
        return n

    def ready_to_manipulate(self) -> bool:
        """Reset success: the object is lifted clear of the table (>= 5 cm), held by the hand (>= 2 contacts,
        within HELD_DISTANCE of the palm centre) and nearly still, so the hand-over can start."""
        pos, _ = self.object_pose()
        lifted = pos[2] - self.spec.bottom > 0.05 and not self.object_on_table()
        held = np.linalg.norm(pos - self.palm_centre()) < HELD_DISTANCE and self.hand_contacts() >= 2
        still = np.linalg.norm(self.data.qvel[self._obj_dof : self._obj_dof + 3]) < 0.15
        return bool(lifted and held and still)

    def object_in_palm(self) -> bool:
        """Palm up with the object resting on the palm face (the in-hand start condition)."""
        pos, _ = self.object_pose()
        rel = pos - self.palm_centre()
        hand_up = self.data.xmat[self._hand_body].reshape(3, 3)[2, 2] > 0.9
        return bool(hand_up and np.linalg.norm(rel[:2]) < 0.075 and -0.005 < rel[2] < 0.06)

    # ------------------------------------------------------------------ scripted hand-over
    def go_to_ready(
        self,
        lift_steps: int = 5,
        curl_steps: int = 5,
        move_steps: int = 6,
        roll_steps: int = 20,
        open_steps: int = 6,
        settle_steps: int = 3,
        on_step: Callable[[], None] | None = None,
    ) -> bool:
        """The set-up's hand-over after a palm-down pick-up: finish lifting to the ready height with the grasp
        held, curl the fingers into a loose fist around the object, move the wrist to WRIST_READY, roll it
        palm up about the finger axis (half-way the palm faces sideways, thumb side down), then uncurl the
        fingers (PIP/DIP first, so the tips lift off the object, then MCP) into the cradle pose. Returns
        whether the object ended up resting in the palm. `on_step` is called after every control step (e.g. to
        record frames)."""
        d = self.data
        start = d.ctrl.copy()

        def step() -> None:
            self.step()
            if on_step is not None:
                on_step()

        here = self.wrist_target()
        self.set_wrist_target(np.array([here[0], here[1], WRIST_READY[2]]))
        for _ in range(lift_steps):
            step()
        for k in range(1, curl_steps + 1):
            self.set_joint_targets(start + (FIST - start) * k / curl_steps)
            step()
        self.set_wrist_target(WRIST_READY)
        for _ in range(move_steps):
            step()
        q0 = d.mocap_quat[self._mocap].copy()
        for k in range(1, roll_steps + 1):
            self.set_wrist_orientation(_slerp(q0, PALM_UP, k / roll_steps))
            step()
        uncurled = FIST.copy()
        uncurled[_FLEX_DISTAL] = CRADLE[_FLEX_DISTAL]
        for k in range(1, open_steps + 1):
            self.set_joint_targets(FIST + (uncurled - FIST) * k / open_steps)
            step()
        for k in range(1, open_steps + 1):
            self.set_joint_targets(uncurled + (CRADLE - uncurled) * k / open_steps)
            step()
        for _ in range(settle_steps):
            step()
        return self.object_in_palm()

    # ------------------------------------------------------------------ rendering
    def _renderer(self) -> tuple[mujoco.Renderer, dict[str, np.ndarray]]:
        tid = threading.get_ident()
        r = self._renderers.get(tid)
        if r is None:
            r = mujoco.Renderer(self.model, self.image_size, self.image_size)
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            self._renderers[tid] = r
            self._buffers[tid] = {
                c: np.empty((self.image_size, self.image_size, 3), np.uint8) for c in self.cameras
            }
        return r, self._buffers[tid]

    def render(self, camera: str) -> np.ndarray:
        """(H, W, 3) uint8 image of one camera (a fresh array each call)."""
        if not self.render_enabled:
            raise RuntimeError(
                "this HandSimulator was made with render=False; pass render=True to get images"
            )
        if camera not in self.cameras:
            raise ValueError(f"camera {camera!r} is not enabled; enabled cameras: {self.cameras}")
        r, bufs = self._renderer()
        r.update_scene(self.data, camera=camera)
        r.render(out=bufs[camera])
        return bufs[camera].copy()

    def render_all(self) -> dict[str, np.ndarray]:
        return {c: self.render(c) for c in self.cameras}

    def close(self) -> None:
        for r in self._renderers.values():
            try:
                r.close()
            # a renderer made in another thread may refuse to close here; it is freed anyway
            except Exception:
                pass
        self._renderers.clear()
        self._buffers.clear()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass


def _slerp(q0: np.ndarray, q1: np.ndarray, a: float) -> np.ndarray:
    q0 = q0 / np.linalg.norm(q0)
    q1 = q1 / np.linalg.norm(q1)
    dot = float(np.dot(q0, q1))
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + a * (q1 - q0)
        return q / np.linalg.norm(q)
    th = math.acos(dot)
    return (math.sin((1 - a) * th) * q0 + math.sin(a * th) * q1) / math.sin(th)
