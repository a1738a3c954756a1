"""The Newton scene: the robot's USD replicated into ``world_count`` worlds on a ground plane, stepped
by MuJoCo Warp.

Conventions of Newton 1.8 that the rest of csd relies on (checked in ``newton/_src/sim/state.py``,
``convert_mj_coords_to_warp_kernel`` and by experiment in ``tests/test_scene.py``):

* ``joint_q`` per world (``JOINT_COORDS``): base position [m] of the base *body frame origin* in world,
  base quaternion (x, y, z, w), then the joint angles [rad] in Newton's order (see ``joint_q_index``).
* ``joint_qd`` per world (``JOINT_DOFS``): the free joint's linear velocity [m/s] is the velocity of the
  base *centre of mass* expressed in the *world* frame (the free joint's parent frame), then its angular
  velocity [rad/s] in the *world* frame, then the joint rates [rad/s].
* ``joint_f`` per world (``JOINT_DOFS``): generalized forces with the same layout [N, N·m]; the first six
  act at the base COM in world frame.

The sizes are ``kernels.layout``'s; :class:`kernels.data.Data` documents these arrays as the kernels read them.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import mujoco_warp
import numpy as np
import torch
import warp as wp

import newton
from csd.checks import existing_file
from csd.config import SceneConfig
from kernels.contacts import accumulate_overflow, group_normal_force
from kernels.layout import (BASE_GROUP, CONTACT_GROUPS, FOOT_GROUPS, HIP_GROUPS, NUM_JOINTS, NUM_LEGS, SHANK_GROUPS,
                            THIGH_GROUPS)
from robots import Robot, get_robot

ROBOTS_DIR = Path(__file__).resolve().parents[2] / "robots"

# MuJoCo Warp's buffers that persist between steps (those SolverMuJoCo.reset clears per world).
_SOLVER_CARRIED = ("qacc_warmstart", "qfrc_applied", "ctrl", "act", "xfrc_applied")

# MuJoCo Warp's most contacts between one primitive and a plane: a sphere touches at one point, a
# cylinder at up to four (its rim), a box at the four corners of its lowest face.
_PLANE_CONTACTS = {
    int(newton.GeoType.SPHERE): 1,
    int(newton.GeoType.CAPSULE): 2,
    int(newton.GeoType.CYLINDER): 4,
    int(newton.GeoType.BOX): 4,
}


def default_scene_usd(robot: str) -> Path:
    return ROBOTS_DIR / f"{robot}_scene.usda"


def _open_stage(path: Path):
    from pxr import Usd, UsdGeom, UsdPhysics, UsdShade

    existing_file(path, "scene USD")
    try:
        stage = Usd.Stage.Open(str(path))
    except Exception as e:  # pxr raises Tf.ErrorException, a plain Exception subclass
        raise ValueError(f"scene USD {path} could not be parsed: {e}") from e
    if stage is None:
        raise ValueError(f"scene USD {path} could not be opened")
    grounds: list[tuple[str, float | None]] = []
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Plane) and prim.HasAPI(UsdPhysics.CollisionAPI):
            material, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial("physics")
            mu = None
            if material:
                attr = UsdPhysics.MaterialAPI(material.GetPrim()).GetDynamicFrictionAttr()
                mu = attr.Get() if attr and attr.HasAuthoredValue() else None
            grounds.append((str(prim.GetPath()), mu))
    return stage, grounds


class Scene:
    """``world_count`` copies of one robot on a shared ground plane, on one Warp device.

    Arrays (all allocated once; the views below alias ``state`` / ``control`` and stay valid for the
    Scene's life, which CUDA graph capture relies on):

    * ``joint_q_2d``, ``joint_qd_2d`` of ``state`` and ``joint_f_2d`` of ``control``: per-world 2-D views (the
      module docstring gives their layout and frames).
    * ``joint_q_index`` / ``joint_qd_index``: (NUM_JOINTS,) int32, column of each canonical joint
      (LF, RF, LH, RH × HAA, HFE, KFE) in a ``joint_q`` / ``joint_qd`` row.
    * ``contact_force`` (world_count, CONTACT_GROUPS) float32 [N], filled by :meth:`update_contacts`.

    Body ids (``base_body``, ``hip_bodies``, ``thigh_bodies``, ``shank_bodies``, canonical leg
    order) are local to one world; world ``w``'s id is ``w * bodies_per_world + id``.
    """

    def __init__(self, cfg: SceneConfig, world_count: int, device: str = "cpu", armature: float = 0.0):
        if not isinstance(world_count, int) or world_count <= 0:
            raise ValueError(f"Scene: world_count must be a positive int, got {world_count!r}")
        if armature < 0.0:
            raise ValueError(f"Scene: armature must be >= 0, got {armature}")
        self.cfg = cfg
        self.robot: Robot = get_robot(cfg.robot)
        if len(self.robot.legs) != NUM_LEGS or len(self.robot.joints) != NUM_JOINTS:
            raise ValueError(f"robot {self.robot.name!r}: csd drives {NUM_LEGS} legs, {NUM_JOINTS} joints; it has "
                             f"{len(self.robot.legs)} legs, {len(self.robot.joints)} joints")
        self.usd_path = Path(cfg.usd) if cfg.usd else default_scene_usd(cfg.robot)
        self.world_count = world_count
        self.device = wp.get_device(device)

        stage, grounds = _open_stage(self.usd_path)
        if len(grounds) > 1:
            raise ValueError(f"scene USD {self.usd_path}: expected at most one ground plane, found {len(grounds)}")
        ground_mu = grounds[0][1] if grounds and grounds[0][1] is not None else self.robot.ground_friction

        robot_builder = newton.ModelBuilder()
        # Colliders carry no mass: every body's mass properties are authored in the USD.
        robot_builder.default_shape_cfg.density = 0.0
        robot_builder.rigid_gap = cfg.contact_gap
        loaded = robot_builder.add_usd(
            stage,
            ignore_paths=[re.escape(path) for path, _ in grounds],
            enable_self_collisions=False,
        )
        if loaded["physics_dt"] is None:
            raise ValueError(f"scene USD {self.usd_path} has no PhysicsScene (it sets gravity and the time step)")
        self.physics_dt: float = float(loaded["physics_dt"])
        self._index_robot(robot_builder)
        for name, q in zip(self.robot.joint_order, self.robot.nominal_q, strict=True):
            robot_builder.joint_q[self._joint_q_start_local[name]] = q
        for j in self._joint_qd_local.values():
            robot_builder.joint_armature[j] = armature

        builder = newton.ModelBuilder(gravity=tuple(float(g) for g in robot_builder.gravity))
        builder.replicate(robot_builder, world_count)
        ground_cfg = newton.ModelBuilder.ShapeConfig(mu=ground_mu, gap=cfg.contact_gap)
        self.ground_shape = builder.add_ground_plane(cfg=ground_cfg)
        self.model = builder.finalize(device=self.device)
        self.state = self.model.state()
        self.control = self.model.control()
        newton.eval_fk(self.model, self.model.joint_q, self.model.joint_qd, self.state)

        self.coords_per_world = self.model.joint_coord_count // world_count
        self.dofs_per_world = self.model.joint_dof_count // world_count
        self.bodies_per_world = self.model.body_count // world_count
        self.shapes_per_world = robot_builder.shape_count
        self.joint_q_2d = self.state.joint_q.reshape((world_count, self.coords_per_world))
        self.joint_qd_2d = self.state.joint_qd.reshape((world_count, self.dofs_per_world))
        self.joint_f_2d = self.control.joint_f.reshape((world_count, self.dofs_per_world))

        self.max_contacts_per_world, self.max_constraints_per_world = self._capacity(robot_builder)
        self.solver = newton.solvers.SolverMuJoCo(
            self.model,
            use_mujoco_contacts=True,
            cone=cfg.cone,
            iterations=cfg.solver_iterations,
            ls_iterations=cfg.ls_iterations,
            nconmax=self.max_contacts_per_world,
            njmax=self.max_constraints_per_world,
            kinematic_switchable_roots=False,
        )
        # Iteration limits cap the solver's accuracy for a step (hit transiently when a robot falls);
        # they are not capacity overflows. Only the latter are warned about and kept in overflow_bits
        # (the solver's overflow observable reports both).
        limits = mujoco_warp.OverflowType.ITERATIONS | mujoco_warp.OverflowType.LS_ITERATIONS
        opt = self.solver.mjw_model.opt
        opt.warn_overflow = int(opt.warn_overflow) & ~int(limits)
        self._capacity_bits = int(mujoco_warp.OverflowType.ALL) & ~int(limits)
        self.contacts = newton.Contacts(self.solver.get_max_contact_count(), 0, device=self.device)
        kinds = {newton.solvers.SolverMuJoCo.ObservableKind.OVERFLOW, newton.solvers.SolverBase.ObservableKind.CONTACT_F}
        self.observables = self.solver.observables(kinds, contacts=self.contacts)
        self._overflow_seen = wp.zeros(world_count, dtype=wp.int32, device=self.device)
        self._setup_contact_groups()
        # SolverMuJoCo.reset's mask has one more entry, global world -1, which stays False.
        self._solver_mask = wp.zeros(world_count + 1, dtype=wp.bool, device=self.device)

    # ----------------------------------------------------------------------------------------------
    # Construction

    def _index_robot(self, b: newton.ModelBuilder) -> None:
        """Map the robot's body and joint names to Newton's (per-world, local) indices."""
        body_ids = {label.rsplit("/", 1)[-1]: i for i, label in enumerate(b.body_label)}
        missing = [body.name for body in self.robot.bodies if body.name not in body_ids]
        if missing:
            raise ValueError(f"scene USD {self.usd_path}: bodies {missing} of robot {self.robot.name!r} not found")
        joint_ids = {label.rsplit("/", 1)[-1]: i for i, label in enumerate(b.joint_label)}
        missing = [name for name in self.robot.joint_order if name not in joint_ids]
        if missing:
            raise ValueError(f"scene USD {self.usd_path}: joints {missing} of robot {self.robot.name!r} not found")
        self.body_ids: dict[str, int] = {body.name: body_ids[body.name] for body in self.robot.bodies}
        self.base_body = self.body_ids[self.robot.base.name]
        legs = self.robot.legs
        self.hip_bodies = tuple(self.body_ids[leg.hip] for leg in legs)
        self.thigh_bodies = tuple(self.body_ids[leg.thigh] for leg in legs)
        self.shank_bodies = tuple(self.body_ids[leg.shank] for leg in legs)
        self._joint_q_start_local = {n: b.joint_q_start[joint_ids[n]] for n in self.robot.joint_order}
        self._joint_qd_local = {n: b.joint_qd_start[joint_ids[n]] for n in self.robot.joint_order}
        self.newton_joint_order = tuple(
            label.rsplit("/", 1)[-1] for label, t in zip(b.joint_label, b.joint_type, strict=True)
            if t != newton.JointType.FREE
        )
        order = self.robot.joint_order
        self.joint_q_index = wp.array([self._joint_q_start_local[n] for n in order], dtype=wp.int32, device=self.device)
        self.joint_qd_index = wp.array([self._joint_qd_local[n] for n in order], dtype=wp.int32, device=self.device)
        self._shape_group = self._shape_groups(b)

    def _shape_groups(self, b: newton.ModelBuilder) -> list[int]:
        """Contact group of each shape of one world (see kernels.layout)."""
        group_of_body = {self.base_body: BASE_GROUP}
        for bodies, leg_groups in ((self.hip_bodies, HIP_GROUPS), (self.thigh_bodies, THIGH_GROUPS),
                                   (self.shank_bodies, SHANK_GROUPS)):
            group_of_body.update(zip(bodies, leg_groups, strict=True))
        foot_of_shank = {shank: (foot, leg.foot) for shank, foot, leg in
                         zip(SHANK_GROUPS, FOOT_GROUPS, self.robot.legs, strict=True)}
        groups = []
        for s in range(b.shape_count):
            g = group_of_body[b.shape_body[s]]
            if g in foot_of_shank and b.shape_label[s].rsplit("/", 1)[-1] == foot_of_shank[g][1]:
                g = foot_of_shank[g][0]
            groups.append(g)
        feet = sorted({g for g in groups if g in FOOT_GROUPS})
        if len(feet) != len(self.robot.legs) or sum(g in FOOT_GROUPS for g in groups) != len(feet):
            named = ", ".join(f"{leg.shank}/{leg.foot}" for leg in self.robot.legs)
            raise ValueError(f"scene USD {self.usd_path}: expected one foot collider per shank ({named})")
        return groups

    def _capacity(self, b: newton.ModelBuilder) -> tuple[int, int]:
        """Per-world contact (nconmax) and constraint-row (njmax) buffers: ``contact_capacity`` and
        ``constraint_capacity``, or where 0 the worst case counted from the colliders of one world
        against the ground, times ``contact_margin_factor``."""
        worst_contacts = 0
        for s in range(b.shape_count):
            geo = int(b.shape_type[s])
            if geo not in _PLANE_CONTACTS:
                raise ValueError(f"scene USD {self.usd_path}: collider {b.shape_label[s]} has unsupported type {geo}")
            worst_contacts += _PLANE_CONTACTS[geo]
        # condim 3 (normal + 2 friction directions): a pyramidal cone takes 2 (condim - 1) rows per
        # contact, an elliptic one condim rows. Each limited joint adds one row.
        rows_per_contact = 4 if self.cfg.cone == "pyramidal" else 3
        limited = sum(1 for n in self.robot.joint_order if math.isfinite(self.robot.joint(n).lower))
        nconmax = math.ceil(self.cfg.contact_margin_factor * worst_contacts)
        njmax = math.ceil(self.cfg.contact_margin_factor * (worst_contacts * rows_per_contact + limited))
        return self.cfg.contact_capacity or nconmax, self.cfg.constraint_capacity or njmax

    def _setup_contact_groups(self) -> None:
        per_world = np.asarray(self._shape_group)
        order = np.argsort(per_world, kind="stable")
        rows = []
        starts = [0]
        for w in range(self.world_count):
            base = w * self.shapes_per_world
            for g in range(CONTACT_GROUPS):
                members = order[per_world[order] == g]
                rows.extend(int(base + m) for m in members)
                starts.append(len(rows))
        self._sensor = newton.sensors.SensorContact(self.model, sensing_shapes=rows, request_contact_attributes=False)
        self._group_start = wp.array(starts, dtype=wp.int32, device=self.device)
        self.contact_force = wp.zeros((self.world_count, CONTACT_GROUPS), dtype=wp.float32, device=self.device)

    # ----------------------------------------------------------------------------------------------
    # Stepping

    def step(self, dt: float) -> None:
        """One physics substep in place: ``state`` ← step(``state``, ``control``)."""
        self.solver.step(self.state, self.state, self.control, self.contacts, dt, observables=self.observables)
        accumulate_overflow(self.observables.overflow, self._capacity_bits, self._overflow_seen)

    @property
    def solver_iterations(self) -> wp.array:
        """(world_count,) int32: the iterations the last substep's constraint solve took per world (at
        most ``SceneConfig.solver_iterations``). On CUDA the solve iterates until every world has
        converged, so its cost follows the maximum over the worlds."""
        return self.solver.mjw_data.solver_niter

    def update_contacts(self) -> None:
        """Fill ``contact_force`` from the contacts of the last :meth:`step` (no host sync on CUDA)."""
        self._sensor.update(None, self.contacts, observables=self.observables)
        group_normal_force(self._sensor.total_force, self._sensor.total_force_friction, self._group_start,
                           self.contact_force)

    def reset_worlds(self, world_mask: wp.array) -> None:
        """Make the masked worlds consistent after their ``joint_q`` / ``joint_qd`` were written:
        recompute their body state by forward kinematics and clear the solver's per-world warm start.

        world_mask: (world_count,) bool (True = reset), on the scene's device.
        """
        if world_mask.shape != (self.world_count,) or world_mask.dtype != wp.bool:
            raise ValueError(
                f"reset_worlds: world_mask must be bool of shape ({self.world_count},), "
                f"got {world_mask.dtype.__name__} {world_mask.shape}"
            )
        wp.copy(self._solver_mask, world_mask, count=self.world_count)
        newton.eval_fk(self.model, self.state.joint_q, self.state.joint_qd, self.state, mask=world_mask)
        # flags=0: keep the joint state the caller wrote; only MuJoCo's per-world buffers are cleared.
        self.solver.reset(self.state, self._solver_mask, flags=0)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """What the next step reads of the scene: Newton's joint and body state, the solver's warm start
        and applied forces, and the overflow bits (copies)."""
        return {name: wp.to_torch(a).clone() for name, a in self._carried().items()}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore :meth:`state_dict` in place (the arrays a captured CUDA graph reads stay where they are)."""
        for name, a in self._carried().items():
            wp.to_torch(a).copy_(state[name])

    def _carried(self) -> dict[str, wp.array]:
        s, solver = self.state, self.solver.mjw_data
        return {"joint_q": s.joint_q, "joint_qd": s.joint_qd, "body_q": s.body_q, "body_qd": s.body_qd,
                "overflow_bits": self._overflow_seen} | {f"solver.{n}": getattr(solver, n) for n in _SOLVER_CARRIED}

    # ----------------------------------------------------------------------------------------------
    # Overflow

    @property
    def overflow_bits(self) -> wp.array:
        """(world_count,) int32: OR of the solver's capacity-overflow bits (SolverMuJoCo.OverflowBits,
        without the iteration limits) over every step since construction."""
        return self._overflow_seen


def describe(scene: Scene) -> str:
    """Bodies, masses, joints and joint order as loaded, for ``csd scene info``."""
    m = scene.model
    mass = m.body_mass.numpy()[: scene.bodies_per_world]
    com = m.body_com.numpy()[: scene.bodies_per_world]
    labels = m.body_label[: scene.bodies_per_world]
    lines = [
        f"scene {scene.usd_path} ({scene.robot.name}), {scene.world_count} world(s) on {scene.device}",
        f"physics dt {scene.physics_dt:g} s; per world: {scene.bodies_per_world} bodies, "
        f"{scene.shapes_per_world} colliders, {scene.coords_per_world} coords, {scene.dofs_per_world} dofs",
        f"solver buffers per world: nconmax {scene.max_contacts_per_world}, njmax {scene.max_constraints_per_world}",
        f"total mass {float(mass.sum()):.5f} kg",
        "bodies (id, name, mass [kg], COM [m]):",
    ]
    for i, label in enumerate(labels):
        lines.append(f"  {i:2d} {label.rsplit('/', 1)[-1]:10s} {mass[i]:9.5f}  ({com[i][0]:+.5f}, {com[i][1]:+.5f}, {com[i][2]:+.5f})")
    lines.append("joints in Newton's order: " + ", ".join(scene.newton_joint_order))
    q_idx = scene.joint_q_index.numpy()
    lines.append("canonical joint → joint_q column: " + ", ".join(
        f"{n}:{int(c)}" for n, c in zip(scene.robot.joint_order, q_idx, strict=True)))
    return "\n".join(lines)
