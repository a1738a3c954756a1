"""The per-world buffers the kernels read and write, each field's shape, dtype and SI units written once here.

:func:`kernels.constants.launch` binds a kernel's ``<field>_in`` / ``_inout`` / ``_out`` argument to the field of
that name of a :class:`Data` or an :class:`Observations`. Every array is allocated once and never rebound (a
captured CUDA graph replays on the same pointers), so both classes are frozen; the kernels write into the
arrays. Rows are worlds (``world_count``); joint columns are in the canonical order (LF, RF, LH, RH × HAA,
HFE, KFE) except in Newton's ``joint_q`` / ``joint_qd`` / ``joint_f``, which ``RunConstants.q_index`` /
``RunConstants.qd_index`` map.
"""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from kernels.layout import CONTACT_GROUPS, JOINT_COORDS, JOINT_DOFS, NUM_JOINTS, NUM_LEGS
from kernels.observations import CRITIC_DIM, POLICY_DIM, STATE_DIM
from kernels.rewards import NUM_TERMS


@dataclass(frozen=True)
class Data:
    """The buffers of one step of the ANYmal-C env: the scene's Newton arrays (views) and the env's own."""

    joint_q: wp.array
    """(world_count, JOINT_COORDS) float32: base position [m] (3), base quaternion (x, y, z, w) [-] (4), joint
    angles [rad], Newton's order; a view of the scene's Newton state."""
    joint_qd: wp.array
    """(world_count, JOINT_DOFS) float32: linear velocity of the base *COM* in the *world* frame [m/s] (3), angular
    velocity in the world frame [rad/s] (3), joint rates [rad/s], Newton's order; a view of the Newton state."""
    joint_f: wp.array
    """(world_count, JOINT_DOFS) float32 [N, N·m]: generalized forces, ``joint_qd``'s layout; a view of the scene's
    Newton control."""
    contact_force: wp.array
    """(world_count, CONTACT_GROUPS) float32 [N]: net normal force from the ground on each contact group
    (``kernels.layout``) after the last substep; the scene's."""
    actions: wp.array
    """(world_count, NUM_JOINTS) float32 [-]: this step's policy actions."""
    prev_actions: wp.array
    """(world_count, NUM_JOINTS) float32 [-]: the previous step's actions (the rewards leave this step's)."""
    q_target: wp.array
    """(world_count, NUM_JOINTS) float32 [rad]: the PD targets q_nom + action_scale · actions."""
    tau: wp.array
    """(world_count, NUM_JOINTS) float32 [N·m]: the last PD substep's joint torques."""
    prev_joint_vel: wp.array
    """(world_count, NUM_JOINTS) float32 [rad/s]: the previous step's joint rates (the rewards leave this step's)."""
    feet_air_time: wp.array
    """(world_count, NUM_LEGS) float32 [s]: time each foot has been off the ground."""
    projected_gravity: wp.array
    """(world_count, 3) float32 [-]: the unit gravity direction in the base frame."""
    terms: wp.array
    """(world_count, NUM_TERMS) float32 [-]: this step's reward terms (``kernels.rewards.TERMS``), weighted × dt."""
    reward: wp.array
    """(world_count,) float32 [-]: the sum of ``terms``."""
    episode_sums: wp.array
    """(world_count, NUM_TERMS) float32 [-]: ``terms`` summed over the episode."""
    episode_length: wp.array
    """(world_count,) int32 [policy steps]: steps into the episode; the env's torch ``episode_length_buf``."""
    done: wp.array
    """(world_count,) float32 [-]: 1 where the episode ended this step (terminated or timed out)."""
    time_out: wp.array
    """(world_count,) float32 [-]: 1 where it timed out without terminating (PPO bootstraps these)."""
    reset_mask: wp.array
    """(world_count,) bool [-]: the worlds to reset (``done`` as a mask)."""
    nonfinite_count: wp.array
    """(1,) int32 [worlds]: the worlds whose ``joint_q`` or ``joint_qd`` went non-finite, since construction."""
    reset_count: wp.array
    """(world_count,) int32 [resets]: each world's resets so far, which select its random stream."""
    spawn_xy: wp.array
    """(world_count, 2) float32 [m]: the base xy of the episode's spawn, world frame."""
    next_state: wp.array
    """(world_count, STATE_DIM) float32 [m, m/s, rad/s, -, rad, rad/s]: ``STATE_FIELDS`` of s_{t+1}, before any reset."""

    @classmethod
    def around(cls, joint_q: wp.array, joint_qd: wp.array, joint_f: wp.array, contact_force: wp.array) -> Data:
        """The scene's arrays and the env's own, zeros, on their device."""
        world_count, device = joint_q.shape[0], joint_q.device
        expected = {"joint_q": (world_count, JOINT_COORDS), "joint_qd": (world_count, JOINT_DOFS),
                    "joint_f": (world_count, JOINT_DOFS), "contact_force": (world_count, CONTACT_GROUPS)}
        given = {"joint_q": joint_q, "joint_qd": joint_qd, "joint_f": joint_f, "contact_force": contact_force}
        for name, shape in expected.items():
            if given[name].shape != shape:
                raise ValueError(f"Data.{name} must have shape {shape}, got {given[name].shape}")

        def zeros(shape, dtype=wp.float32) -> wp.array:
            return wp.zeros(shape, dtype=dtype, device=device)

        W = world_count
        return cls(
            **given,
            actions=zeros((W, NUM_JOINTS)), prev_actions=zeros((W, NUM_JOINTS)), q_target=zeros((W, NUM_JOINTS)),
            tau=zeros((W, NUM_JOINTS)), prev_joint_vel=zeros((W, NUM_JOINTS)), feet_air_time=zeros((W, NUM_LEGS)),
            projected_gravity=zeros((W, 3)), terms=zeros((W, NUM_TERMS)), reward=zeros(W),
            episode_sums=zeros((W, NUM_TERMS)), episode_length=zeros(W, wp.int32), done=zeros(W),
            time_out=zeros(W), reset_mask=zeros(W, wp.bool), nonfinite_count=zeros(1, wp.int32),
            reset_count=zeros(W, wp.int32), spawn_xy=zeros((W, 2)), next_state=zeros((W, STATE_DIM)),
        )


@dataclass(frozen=True)
class Observations:
    """One set of observation buffers, each ending with the skill z of ``skill_dim`` columns but ``state``."""

    policy: wp.array
    """(world_count, POLICY_DIM + skill_dim) float32 [m/s, rad/s, -, rad, rad/s, -]: ``POLICY_FIELDS``, then z."""
    critic: wp.array
    """(world_count, CRITIC_DIM + skill_dim) float32 [m/s, rad/s, -, rad, rad/s, -, m, -]: ``CRITIC_FIELDS``, then z."""
    state: wp.array
    """(world_count, STATE_DIM) float32 [m, m/s, rad/s, -, rad, rad/s]: ``STATE_FIELDS``, what the encoder φ sees."""
    skill: wp.array
    """(world_count, skill_dim) float32 [-]: the skill z."""

    @classmethod
    def zeros(cls, world_count: int, skill_dim: int, device) -> Observations:
        def zeros(width: int) -> wp.array:
            return wp.zeros((world_count, width), dtype=wp.float32, device=device)

        return cls(policy=zeros(POLICY_DIM + skill_dim), critic=zeros(CRITIC_DIM + skill_dim), state=zeros(STATE_DIM),
                   skill=zeros(skill_dim))
