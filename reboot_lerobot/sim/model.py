"""Authored MJCF of the scene: a D'Hand-like 16-DoF hand on a mocap-driven wrist, a table and one object.

Kinematics follow the ROBEL D'Hand (Apache-2.0, github.com/google-research/robel): three fingers with
ADB/MCP/PIP/DIP and a thumb with MCP/ADB/PIP/DIP, position-controlled like its Dynamixel servos. Geometry is
our own, from capsules and boxes, so nothing is downloaded.

Frames. World: x from the robot **to the wall**, y to the robot's left, z up; the table top is z = 0, centred
at the origin. Hand (the `hand` body, its origin = the palm centre): fingers extend along hand +x, the palm
face is hand +z, the thumb sits on the hand -y side. Palm up (in-hand phase) the hand frame equals the world
frame, so the fingers point at the wall; palm down (reset phase) the hand is turned 180 degrees about x.

The hand is a free body welded to a mocap body: the arm is in no action space, the Sawyer's own end-effector
controller moves the wrist to a commanded position, and a mocap weld gives that behaviour without 7 DoFs of
arm physics. `HandSimulator` rate-limits the mocap like a Cartesian controller would.
"""

from __future__ import annotations

import mujoco

from reboot_lerobot.hand.constants import joint_range
from reboot_lerobot.hand.features import FINGER_JOINTS
from reboot_lerobot.sim.objects import object_spec

# Position-servo gain (N m / rad) and torque limit (N m): Dynamixel-class servos, softened to a compliant
# position loop as the D'Hand runs them.
GAINS: dict[str, tuple[float, float]] = {
    "adb": (2.0, 0.8),
    "mcp": (3.0, 1.5),
    "pip": (2.0, 1.0),
    "dip": (1.5, 0.6),
}

PALM_HALF = (0.065, 0.06, 0.012)  # palm box half sizes (m); its face is at hand z = +PALM_HALF[2]
FINGER_Y = {"ff": -0.04, "mf": 0.0, "rf": 0.04}
LINKS = (0.050, 0.040, 0.030)  # proximal, middle, distal lengths (m)
LINK_R = 0.0105
# Rubber pads on the palmar side of the middle and distal phalanges (the objects' own friction governs
# contacts with the printed shells; the pads' higher friction and priority govern theirs).
PAD_R = 0.008
PAD_OFFSET = LINK_R - PAD_R + 0.0015  # pads stand 1.5 mm proud of the shell on the palmar (+z) side
SHELL_FRICTION = 0.6
TABLE_HALF = (0.35, 0.35, 0.02)
RIM = 0.014  # the side pads rise this far above the palm face (m)


def _finger(f: str) -> str:
    """One long finger along hand +x; flexion (positive) curls it toward the palm face (+z)."""
    y = FINGER_Y[f]
    l1, l2, l3 = LINKS
    return f"""
      <body name="{f}_proximal" pos="{PALM_HALF[0] + 0.004} {y} 0.004">
        <joint name="{f}_adb" axis="0 0 1" range="{joint_range(f + "_adb")[0]} {joint_range(f + "_adb")[1]}"/>
        <joint name="{f}_mcp" axis="0 -1 0" range="{joint_range(f + "_mcp")[0]} {joint_range(f + "_mcp")[1]}"/>
        <geom name="{f}_proximal" class="link" fromto="0 0 0 {l1} 0 0"/>
        <body name="{f}_middle" pos="{l1} 0 0">
          <joint name="{f}_pip" axis="0 -1 0" range="{joint_range(f + "_pip")[0]} {joint_range(f + "_pip")[1]}"/>
          <geom name="{f}_middle" class="link" fromto="0 0 0 {l2} 0 0"/>
          <geom name="{f}_middle_pad" class="pad" fromto="0.008 0 {PAD_OFFSET} {l2 - 0.008} 0 {PAD_OFFSET}"/>
          <body name="{f}_distal" pos="{l2} 0 0">
            <joint name="{f}_dip" axis="0 -1 0" range="{joint_range(f + "_dip")[0]} {joint_range(f + "_dip")[1]}"/>
            <geom name="{f}_distal" class="tip" fromto="0 0 0 {l3} 0 0"/>
            <geom name="{f}_distal_pad" class="pad" fromto="0.006 0 {PAD_OFFSET} {l3} 0 {PAD_OFFSET}"/>
            <site name="{f}_tip" pos="{l3 + LINK_R} 0 0" size="0.004"/>
          </body>
        </body>
      </body>"""  # noqa: E501


def _thumb() -> str:
    """The thumb at the palm's heel corner on the hand -y side, pointing back and slightly out (25 degrees
    from the wrist axis), like a human thumb at the thenar: MCP lifts it toward the palm face, ADB swings it
    sideways, PIP/DIP curl it across the palm toward the fingers, so that thumb and fingers oppose each
    other."""
    r = {j: joint_range(j) for j in ("th_mcp", "th_adb", "th_pip", "th_dip")}
    return f"""
      <body name="th_base" pos="{-PALM_HALF[0] + 0.01} {-PALM_HALF[1] + 0.025} 0.004" euler="0 0 -1.134">
        <joint name="th_mcp" axis="-1 0 0" range="{r['th_mcp'][0]} {r['th_mcp'][1]}"/>
        <geom name="th_base" class="link" fromto="0 0 0 0 -0.018 0"/>
        <body name="th_proximal" pos="0 -0.018 0">
          <joint name="th_adb" axis="0 0 1" range="{r['th_adb'][0]} {r['th_adb'][1]}"/>
          <geom name="th_proximal" class="link" fromto="0 0 0 0 -0.040 0"/>
          <body name="th_middle" pos="0 -0.040 0">
            <joint name="th_pip" axis="-1 0 0" range="{r['th_pip'][0]} {r['th_pip'][1]}"/>
            <geom name="th_middle" class="link" fromto="0 0 0 0 -0.032 0"/>
            <geom name="th_middle_pad" class="pad" fromto="0 -0.008 {PAD_OFFSET} 0 -0.024 {PAD_OFFSET}"/>
            <body name="th_distal" pos="0 -0.032 0">
              <joint name="th_dip" axis="-1 0 0" range="{r['th_dip'][0]} {r['th_dip'][1]}"/>
              <geom name="th_distal" class="tip" fromto="0 0 0 0 -0.026 0"/>
              <geom name="th_distal_pad" class="pad" fromto="0 -0.006 {PAD_OFFSET} 0 -0.026 {PAD_OFFSET}"/>
              <site name="th_tip" pos="0 {-0.026 - LINK_R} 0" size="0.004"/>
            </body>
          </body>
        </body>
      </body>"""


def _actuators() -> str:
    lines = []
    for j in FINGER_JOINTS:
        kind = j.split("_")[1]
        kp, fmax = GAINS[kind]
        lo, hi = joint_range(j)
        lines.append(
            f'<position name="{j}" joint="{j}" kp="{kp}" ctrlrange="{lo} {hi}" forcerange="{-fmax} {fmax}" '
            f'forcelimited="true"/>'
        )
    return "\n    ".join(lines)


def _excludes() -> str:
    """Adjacent links never collide (the real joints are hinged); the palm is excluded from each finger
    base."""
    pairs = []
    for f in ("ff", "mf", "rf"):
        pairs += [("hand", f"{f}_proximal"), (f"{f}_proximal", f"{f}_middle"), (f"{f}_middle", f"{f}_distal")]
    pairs += [("hand", "th_base"), ("hand", "th_proximal"), ("th_base", "th_proximal"),
              ("th_proximal", "th_middle"), ("th_middle", "th_distal")]
    return "\n    ".join(f'<exclude body1="{a}" body2="{b}"/>' for a, b in pairs)


def scene_xml(object_name: str = "three_prong") -> str:
    """The full MJCF text of the scene with one object."""
    obj = object_spec(object_name)
    px, py, pz = PALM_HALF
    return f"""<mujoco model="reboot_hand_{object_name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="pyramidal">
    <!-- Convex collisions (the 3-prong's cylinder hub, the football's ellipsoid) through libccd, not the native
         CCD that changed between releases (single hand-over trajectories flipped from 4.0.1 to 4.2.0): with libccd
         4.0.1, 4.1.0 and 4.2.0 give the same pick-up counts and pixels (docs/results/sim_engine). -->
    <flag nativeccd="disable"/>
  </option>
  <visual>
    <quality shadowsize="0" offsamples="0" numslices="10" numstacks="4" numquads="1"/>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0.05 0.05 0.05"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.55 0.45 0.35" rgb2="0.5 0.4 0.3" width="64" height="64"/>
    <material name="wood" texture="grid" texrepeat="4 4"/>
  </asset>
  <default>
    <joint damping="0.2" armature="0.002" limited="true"/>
    <geom condim="3" friction="1.0 0.005 0.0001" solref="0.004 1"/>
    <default class="hand">
      <geom rgba="0.80 0.80 0.78 1" mass="0.04"/>
      <default class="link"><geom type="capsule" size="{LINK_R}" friction="{SHELL_FRICTION} 0.005 0.0001"/></default>
      <default class="tip"><geom type="capsule" size="{LINK_R}" rgba="0.25 0.25 0.25 1" friction="{SHELL_FRICTION} 0.005 0.0001"/></default>
      <default class="pad"><geom type="capsule" size="{PAD_R}" rgba="0.15 0.15 0.15 1" mass="0.005" priority="2"
                                 friction="1.3 0.01 0.0005"/></default>
    </default>
    <default class="obj"><geom rgba="{obj.rgba}"/></default>
  </default>
  <worldbody>
    <light name="sun" pos="0 0 1.5" dir="0 0 -1" directional="true" castshadow="false" diffuse="0.5 0.5 0.5"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="2 2 1" rgba="0.3 0.3 0.32 1"/>
    <geom name="table" type="box" pos="0 0 {-TABLE_HALF[2]}" size="{TABLE_HALF[0]} {TABLE_HALF[1]} {TABLE_HALF[2]}"
          material="wood" friction="0.3 0.005 0.0001" priority="3"/>
    <geom name="wall" type="box" pos="0.75 0 0.2" size="0.01 1 0.6" rgba="0.85 0.85 0.9 1" contype="0" conaffinity="0"/>
    <camera name="overhead" pos="0.03 0 0.56" xyaxes="0 -1 0 1 0 0" fovy="50"/>
    <body name="wrist_mocap" mocap="true" pos="0 0 0.25"/>
    <body name="hand" childclass="hand" pos="0 0 0.25" gravcomp="1">
      <freejoint name="hand_free"/>
      <geom name="palm" type="box" size="{px} {py} {pz}" mass="0.35" rgba="0.7 0.7 0.68 1"/>
      <geom name="heel" type="box" pos="{-px - 0.006} {(py - 0.012) / 2} {(pz + 0.032) / 2}" size="0.008 {(py + 0.012) / 2} {(pz + 0.032) / 2}"
            mass="0.05"/>
      <geom name="edge" type="box" pos="0.0 {py + 0.004} {(pz + RIM) / 2}" size="{px} 0.005 {(pz + RIM) / 2}" mass="0.02"/>
      <geom name="edge_th" type="box" pos="{(px - 0.035) / 2} {-py - 0.004} {(pz + RIM) / 2}"
            size="{(px + 0.035) / 2} 0.005 {(pz + RIM) / 2}" mass="0.02"/>
      <geom name="mount" type="cylinder" pos="{-px - 0.04} 0 -0.01" euler="0 1.5708 0" size="0.03 0.03" mass="0.1"
            rgba="0.3 0.3 0.3 1" contype="0" conaffinity="0"/>
      <site name="palm_centre" pos="0 0 {pz}" size="0.004"/>
      <camera name="palm" pos="{-px - 0.03} 0 {pz + 0.09}" xyaxes="0 -1 0 0.569 0 0.822" fovy="70"/>
      {_finger("ff")}
      {_finger("mf")}
      {_finger("rf")}
      {_thumb()}
    </body>
    <body name="object" childclass="obj" pos="0 0 0.3">
      <freejoint name="object_free"/>
      {obj.geoms}
    </body>
  </worldbody>
  <equality>
    <weld name="wrist" body1="wrist_mocap" body2="hand" solref="0.004 1"/>
  </equality>
  <contact>
    {_excludes()}
  </contact>
  <actuator>
    {_actuators()}
  </actuator>
</mujoco>
"""  # noqa: E501


def build_model(object_name: str = "three_prong") -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(scene_xml(object_name))
