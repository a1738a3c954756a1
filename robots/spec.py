"""A legged robot as one typed value: everything csd reads about a robot, and nothing else names a body, a joint
or a limit.

Conventions: SI units (m, kg, rad, N·m). Quaternions are (w, x, y, z), USD's ``Gf.Quat`` order. A body frame is
the child frame of its revolute joint; inertia is about the body COM in the body frame. Joint frames are USD
``localPos0``/``localRot0`` on the parent and ``localRot1`` on the child with ``localPos1 = 0``; every joint turns
about +X of its frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

@dataclass(frozen=True)
class Collision:
    """One collision primitive in its body's frame.

    ``kind`` "box" uses ``size`` (full side lengths [m]); "cylinder" and "capsule" use ``radius`` and ``length``
    [m] (the cylinder part) along the primitive's local z; "sphere" uses ``radius``. ``source_link`` names the
    link of the source file the primitive came from; ``name``, where given, is the collider's prim name (a leg's
    foot is found by it), else ``<kind>_<index>``.
    """

    kind: Literal["box", "cylinder", "capsule", "sphere"]
    source_link: str
    pos: Vec3
    quat_wxyz: Quat
    size: Vec3 = (0.0, 0.0, 0.0)
    radius: float = 0.0
    length: float = 0.0
    name: str = ""


@dataclass(frozen=True)
class Body:
    """A rigid body: mass [kg], COM [m], inertia about the COM [kg·m²] as (Ixx, Iyy, Izz, Ixy, Ixz, Iyz),
    and its frame's pose in the base frame at q = 0."""

    name: str
    mass: float
    com: Vec3
    inertia: tuple[float, float, float, float, float, float]
    pos: Vec3
    quat_wxyz: Quat
    collisions: tuple[Collision, ...]


@dataclass(frozen=True)
class Joint:
    """A revolute joint about +X of its frame; limits [rad]. ``axis_sign`` -1 where the source's axis pointed
    the other way and both frames were flipped to keep its sign convention."""

    name: str
    parent: str
    child: str
    pos0: Vec3
    rot0_wxyz: Quat
    rot1_wxyz: Quat
    axis_sign: int
    lower: float
    upper: float


@dataclass(frozen=True)
class Drive:
    """One joint's drive, a DC motor's torque–speed curve (Isaac Lab's ``DCMotorCfg``) behind a PD loop: the
    torque it can give falls linearly from ``saturation_effort`` at rest to 0 at ``velocity_limit``, clipped to
    ±``effort_limit``; past the velocity limit it can only brake. Torques [N·m], speed [rad/s], gains kp
    [N·m/rad] and kd [N·m·s/rad], armature [kg·m²] (reflected rotor inertia)."""

    saturation_effort: float
    effort_limit: float
    velocity_limit: float
    kp: float
    kd: float
    armature: float


@dataclass(frozen=True)
class Leg:
    """One leg by role: its hip, thigh and shank bodies, its joints from the body outwards (abduction, hip
    flexion, knee) and the name of its foot collider on the shank."""

    name: str
    hip: str
    thigh: str
    shank: str
    joints: tuple[str, str, str]
    foot: str


@dataclass(frozen=True)
class Source:
    """Where the description comes from: the file, its revision (a commit or a checksum) and its licence."""

    file: str
    revision: str
    licence: str


@dataclass(frozen=True)
class Robot:
    """A quadruped: bodies (base first), joints, legs in csd's canonical order (front left, front right, hind
    left, hind right), one drive per joint in ``joint_order``, the nominal stance in that order, the base height
    at touch-down in that stance and at a reset, the base height the base_height term pulls towards, the action
    scale [rad per unit action] and the ground friction."""

    name: str
    bodies: tuple[Body, ...]
    joints: tuple[Joint, ...]
    legs: tuple[Leg, ...]
    drives: tuple[Drive, ...]
    nominal_q: tuple[float, ...]
    touchdown_height: float
    spawn_height: float
    base_height_target: float
    action_scale: float
    ground_friction: float
    source: Source

    def __post_init__(self) -> None:
        joints = {j.name for j in self.joints}
        bodies = {b.name: b for b in self.bodies}
        order = self.joint_order
        if set(order) != joints or len(set(order)) != len(order):
            raise ValueError(f"robot {self.name!r}: the legs' joints {list(order)} are not its joints {sorted(joints)}")
        for leg in self.legs:
            for part in (leg.hip, leg.thigh, leg.shank):
                if part not in bodies:
                    raise ValueError(f"robot {self.name!r}: leg {leg.name} names body {part!r}, which it lacks")
            if sum(c.name == leg.foot for c in bodies[leg.shank].collisions) != 1:
                raise ValueError(f"robot {self.name!r}: leg {leg.name}'s shank {leg.shank} needs one collider "
                                 f"named {leg.foot!r}")
        for what, values in (("drives", self.drives), ("nominal_q", self.nominal_q)):
            if len(values) != len(order):
                raise ValueError(f"robot {self.name!r}: {len(values)} {what} for {len(order)} joints")
        for name, value in (("touchdown_height", self.touchdown_height), ("spawn_height", self.spawn_height),
                            ("action_scale", self.action_scale), ("base_height_target", self.base_height_target)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"robot {self.name!r}: {name} must be > 0, got {value}")

    @property
    def base(self) -> Body:
        return self.bodies[0]

    @property
    def joint_order(self) -> tuple[str, ...]:
        """The canonical joint order: per leg in leg order, its joints from the body outwards."""
        return tuple(j for leg in self.legs for j in leg.joints)

    def joint(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(f"robot {self.name!r} has no joint {name!r}")

    def drive(self, name: str) -> Drive:
        """The drive of joint ``name``."""
        return self.drives[self.joint_order.index(name)]

    def uniform(self, field: str) -> float:
        """The one value of drive ``field`` that every joint shares (csd's config holds one kp, kd and armature
        for every joint); a ValueError where the joints differ."""
        values = {getattr(d, field) for d in self.drives}
        if len(values) != 1:
            raise ValueError(f"robot {self.name!r}: its joints have different {field} {sorted(values)}; csd "
                             f"drives every joint with one {field}")
        return values.pop()
