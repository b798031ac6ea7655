"""The paper's three objects, built from MuJoCo primitives (MJCF fragments).

Each object's frame: identity = lying as it rests in the palm (see `reboot_lerobot.tasks`). Sizes, masses and
friction are plausible for the real objects (a 3-D printed valve, a PVC T-pipe, a foam toy football).
"""

from __future__ import annotations

from dataclasses import dataclass

OBJECTS: tuple[str, ...] = ("three_prong", "t_pipe", "football")


@dataclass(frozen=True)
class ObjectSpec:
    name: str
    rgba: str
    bottom: float  # distance from the object origin to its lowest point when lying flat (m)
    radius: float  # bounding radius in its xy plane (m), used to keep spawns on the table
    geoms: str  # MJCF geoms in the object frame


_COMMON = 'condim="4" friction="1.0 0.01 0.0005" solref="0.004 1" priority="1"'

_THREE_PRONG = ObjectSpec(
    name="three_prong",
    rgba="0.45 0.15 0.65 1",  # purple
    bottom=0.011,
    radius=0.060,
    geoms="\n".join(
        [f'<geom name="obj_hub" type="cylinder" size="0.018 0.011" mass="0.02" {_COMMON}/>']
        + [
            f'<geom name="obj_leg{i}" type="capsule" fromto="0 0 0 {x:.5f} {y:.5f} 0" size="0.010" '
            f'mass="0.02" {_COMMON}/>'
            for i, (x, y) in enumerate([(0.05, 0.0), (-0.025, 0.0433013), (-0.025, -0.0433013)])
        ]
    ),
)

_T_PIPE = ObjectSpec(
    name="t_pipe",
    rgba="0.06 0.06 0.06 1",  # black
    bottom=0.012,
    radius=0.075,
    geoms="\n".join(
        [
            '<geom name="obj_stem" type="capsule" fromto="0.012 0 0 0.075 0 0" size="0.012" mass="0.03" '
            f'{_COMMON}/>',
            '<geom name="obj_bar" type="capsule" fromto="0 -0.045 0 0 0.045 0" size="0.012" mass="0.035" '
            f'{_COMMON}/>',
        ]
    ),
)

_FOOTBALL = ObjectSpec(
    name="football",
    rgba="0.10 0.30 0.85 1",  # blue
    bottom=0.032,
    radius=0.075,
    geoms=f'<geom name="obj_ball" type="ellipsoid" size="0.075 0.032 0.032" mass="0.05" {_COMMON}/>\n'
    '<geom name="obj_lace" type="box" size="0.025 0.003 0.001" pos="0 0 0.032" rgba="1 1 1 1" '
    'contype="0" conaffinity="0" mass="0"/>',
)

OBJECT_SPECS: dict[str, ObjectSpec] = {s.name: s for s in (_THREE_PRONG, _T_PIPE, _FOOTBALL)}


def object_spec(name: str) -> ObjectSpec:
    if name not in OBJECT_SPECS:
        raise ValueError(f"unknown object {name!r}; choose one of {OBJECTS}")
    return OBJECT_SPECS[name]
