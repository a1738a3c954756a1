"""Observation layouts and the kernel that packs them.

The layouts are named ``(field, width)`` tuples shared with the torch side: :func:`slices` turns
one into column slices. Every row of ``policy`` and ``critic`` ends with the skill ``z`` (d columns
after the layout); ``state`` (what the encoder φ sees) has none.

Base state convention (Newton 1.8, free joint whose parent is the world with identity anchor
frames, which is what the USD importer and ``add_joint_free`` build):

* ``joint_q[0:3]`` position of the base body origin in the world [m], ``joint_q[3:7]`` its
  orientation as a quaternion (x, y, z, w), base → world.
* ``joint_qd[0:3]`` linear velocity of the base *centre of mass* in the world frame [m/s],
  ``joint_qd[3:6]`` angular velocity in the world frame [rad/s] (checked against
  ``SolverMuJoCo``: the finite-differenced origin displacement of a spinning body with an offset
  COM matches ``v_com − ω × R c``, not ``v_com``).

Observations use :func:`base_velocity_in_base_frame`: the velocity of the base frame *origin*
and the angular velocity, both in the base frame. Joint positions are relative to the nominal
pose, the quaternion is the simulator's (or, with ``m.unique_quat``, flipped to w ≥ 0: no single sign
choice is continuous, and that one jumps at every rotation by π), ``base_pos`` is the base origin in the
world frame (every world shares the origin: worlds do not collide with one another, so none is
spaced out), ``base_height`` is the base origin's world z (flat ground), ``feet_contact`` is 1
where a foot sphere's force exceeds the threshold.

Two launchers: :func:`pack_state` (``state`` and projected gravity of the post-physics,
pre-reset s', for the encoder transition and the rewards) and :func:`pack_observations`
(everything, after the reset, for the next observation). Both write ``state`` through one
function, so the two can never disagree.
"""

import warp as wp

from kernels.constants import RunConstants, launch
from kernels.layout import FOOT_GROUP0, NUM_JOINTS, NUM_LEGS

Fields = tuple[tuple[str, int], ...]

POLICY_FIELDS: Fields = (
    ("base_lin_vel", 3),
    ("base_ang_vel", 3),
    ("base_quat", 4),
    ("joint_pos", NUM_JOINTS),
    ("joint_vel", NUM_JOINTS),
    ("actions", NUM_JOINTS),
)
CRITIC_FIELDS: Fields = POLICY_FIELDS + (("base_height", 1), ("feet_contact", NUM_LEGS))
STATE_FIELDS: Fields = (
    ("base_pos", 3),
    ("base_lin_vel", 3),
    ("base_ang_vel", 3),
    ("base_quat", 4),
    ("joint_pos", NUM_JOINTS),
    ("joint_vel", NUM_JOINTS),
)


def size(fields: Fields) -> int:
    """Total width of a layout."""
    return sum(n for _, n in fields)


def slices(fields: Fields) -> dict[str, slice]:
    """Column slice of every field of a layout, in order."""
    out: dict[str, slice] = {}
    start = 0
    for name, n in fields:
        if name in out:
            raise ValueError(f"observation layout names field {name!r} twice")
        out[name] = slice(start, start + n)
        start += n
    return out


POLICY_DIM = wp.constant(size(POLICY_FIELDS))
CRITIC_DIM = wp.constant(size(CRITIC_FIELDS))
STATE_DIM = wp.constant(size(STATE_FIELDS))

_P = slices(POLICY_FIELDS)
_C = slices(CRITIC_FIELDS)
_S = slices(STATE_FIELDS)
_P_LIN = wp.constant(_P["base_lin_vel"].start)
_P_ANG = wp.constant(_P["base_ang_vel"].start)
_P_QUAT = wp.constant(_P["base_quat"].start)
_P_JPOS = wp.constant(_P["joint_pos"].start)
_P_JVEL = wp.constant(_P["joint_vel"].start)
_P_ACT = wp.constant(_P["actions"].start)
_C_HEIGHT = wp.constant(_C["base_height"].start)
_C_FEET = wp.constant(_C["feet_contact"].start)
_S_POS = wp.constant(_S["base_pos"].start)
_S_LIN = wp.constant(_S["base_lin_vel"].start)
_S_ANG = wp.constant(_S["base_ang_vel"].start)
_S_QUAT = wp.constant(_S["base_quat"].start)
_S_JPOS = wp.constant(_S["joint_pos"].start)
_S_JVEL = wp.constant(_S["joint_vel"].start)


@wp.func
def base_velocity_in_base_frame(rot: wp.quat, v_com_world: wp.vec3, omega_world: wp.vec3, base_com: wp.vec3):
    """Base twist in the base frame from Newton's free-joint velocities.

    Args:
        rot: base orientation (x, y, z, w), base → world (``joint_q[3:7]``).
        v_com_world: [m/s] base COM velocity in the world frame (``joint_qd[0:3]``).
        omega_world: [rad/s] base angular velocity in the world frame (``joint_qd[3:6]``).
        base_com: [m] base COM in the base frame (Newton's ``Model.body_com`` of the base).

    Returns:
        ([m/s] velocity of the base frame origin, [rad/s] angular velocity), both in the base frame.
    """
    omega_b = wp.quat_rotate_inv(rot, omega_world)
    v_b = wp.quat_rotate_inv(rot, v_com_world) - wp.cross(omega_b, base_com)
    return v_b, omega_b


@wp.func
def _base_state(m: RunConstants, joint_q: wp.array2d(dtype=wp.float32), joint_qd: wp.array2d(dtype=wp.float32), w: int):
    """(orientation, base-frame origin velocity, base-frame angular velocity, base-frame gravity)."""
    rot = wp.quat(joint_q[w, 3], joint_q[w, 4], joint_q[w, 5], joint_q[w, 6])
    v_com = wp.vec3(joint_qd[w, 0], joint_qd[w, 1], joint_qd[w, 2])
    omega = wp.vec3(joint_qd[w, 3], joint_qd[w, 4], joint_qd[w, 5])
    v_b, omega_b = base_velocity_in_base_frame(rot, v_com, omega, m.base_com)
    g_b = wp.quat_rotate_inv(rot, wp.vec3(0.0, 0.0, -1.0))
    if m.unique_quat and rot[3] < 0.0:
        rot = -rot
    return rot, v_b, omega_b, g_b


@wp.func
def _write_state(
    m: RunConstants,
    joint_q: wp.array2d(dtype=wp.float32),
    joint_qd: wp.array2d(dtype=wp.float32),
    w: int,
    rot: wp.quat,
    v_b: wp.vec3,
    omega_b: wp.vec3,
    g_b: wp.vec3,
    state: wp.array2d(dtype=wp.float32),
    projected_gravity: wp.array2d(dtype=wp.float32),
):
    for k in range(3):
        state[w, _S_POS + k] = joint_q[w, k]
    for k in range(3):
        state[w, _S_LIN + k] = v_b[k]
        state[w, _S_ANG + k] = omega_b[k]
        projected_gravity[w, k] = g_b[k]
    for k in range(4):
        state[w, _S_QUAT + k] = rot[k]
    for j in range(NUM_JOINTS):
        state[w, _S_JPOS + j] = joint_q[w, m.q_index[j]] - m.q_nom[j]
        state[w, _S_JVEL + j] = joint_qd[w, m.qd_index[j]]


@wp.kernel
def _pack_state(
    m: RunConstants,
    joint_q_in: wp.array2d(dtype=wp.float32),
    joint_qd_in: wp.array2d(dtype=wp.float32),
    next_state_out: wp.array2d(dtype=wp.float32),
    projected_gravity_out: wp.array2d(dtype=wp.float32),
):
    w = wp.tid()
    rot, v_b, omega_b, g_b = _base_state(m, joint_q_in, joint_qd_in, w)
    _write_state(m, joint_q_in, joint_qd_in, w, rot, v_b, omega_b, g_b, next_state_out, projected_gravity_out)


def pack_state(m: RunConstants, d) -> None:
    """The state row and projected gravity alone, for the post-physics, pre-reset state s'.

    Same values as :func:`pack_observations` writes to ``state`` / ``projected_gravity``; use it
    before rewards and resets (the transition's s' and the orientation reward), and
    :func:`pack_observations` after the reset for the next observation.

    Args:
        m: the run's constants.
        d: the env's :class:`kernels.data.Data` (reads ``joint_q``, ``joint_qd``; writes ``next_state``,
            ``projected_gravity``).
    """
    if d.next_state.shape[1] != STATE_DIM:
        raise ValueError(f"state buffer must be (·, {STATE_DIM}), got {d.next_state.shape}")
    launch(_pack_state, d.joint_q.shape[0], m, d)


@wp.func
def _put(policy: wp.array2d(dtype=wp.float32), critic: wp.array2d(dtype=wp.float32), w: int, col: int, x: float):
    # The critic repeats the policy's proprioception in the same columns.
    policy[w, col] = x
    critic[w, col] = x


@wp.kernel
def _pack_observations(
    m: RunConstants,
    joint_q_in: wp.array2d(dtype=wp.float32),
    joint_qd_in: wp.array2d(dtype=wp.float32),
    actions_in: wp.array2d(dtype=wp.float32),
    contact_force_in: wp.array2d(dtype=wp.float32),
    skill_in: wp.array2d(dtype=wp.float32),
    policy_out: wp.array2d(dtype=wp.float32),
    critic_out: wp.array2d(dtype=wp.float32),
    state_out: wp.array2d(dtype=wp.float32),
    projected_gravity_out: wp.array2d(dtype=wp.float32),
):
    w = wp.tid()
    rot, v_b, omega_b, g_b = _base_state(m, joint_q_in, joint_qd_in, w)
    _write_state(m, joint_q_in, joint_qd_in, w, rot, v_b, omega_b, g_b, state_out, projected_gravity_out)

    for k in range(3):
        _put(policy_out, critic_out, w, _P_LIN + k, v_b[k])
        _put(policy_out, critic_out, w, _P_ANG + k, omega_b[k])
    for k in range(4):
        _put(policy_out, critic_out, w, _P_QUAT + k, rot[k])
    for j in range(NUM_JOINTS):
        _put(policy_out, critic_out, w, _P_JPOS + j, joint_q_in[w, m.q_index[j]] - m.q_nom[j])
        _put(policy_out, critic_out, w, _P_JVEL + j, joint_qd_in[w, m.qd_index[j]])
        _put(policy_out, critic_out, w, _P_ACT + j, actions_in[w, j])

    critic_out[w, _C_HEIGHT] = joint_q_in[w, 2]
    for f in range(NUM_LEGS):
        in_contact = 0.0
        if contact_force_in[w, FOOT_GROUP0 + f] > m.contact_threshold:
            in_contact = 1.0
        critic_out[w, _C_FEET + f] = in_contact

    for k in range(skill_in.shape[1]):
        policy_out[w, POLICY_DIM + k] = skill_in[w, k]
        critic_out[w, CRITIC_DIM + k] = skill_in[w, k]


def pack_observations(m: RunConstants, d, obs) -> None:
    """Fill one observation set and the projected gravity the rewards use.

    Args:
        m: the run's constants.
        d: the env's :class:`kernels.data.Data` (reads ``joint_q``, ``joint_qd``, ``actions``, ``contact_force``;
            writes ``projected_gravity``).
        obs: the :class:`kernels.data.Observations` to fill (``skill`` read, the others written).
    """
    k = obs.skill.shape[1]
    if obs.policy.shape[1] != POLICY_DIM + k or obs.critic.shape[1] != CRITIC_DIM + k or obs.state.shape[1] != STATE_DIM:
        raise ValueError(
            f"observation buffers must be (·, {POLICY_DIM}+{k}), (·, {CRITIC_DIM}+{k}), (·, {STATE_DIM}); "
            f"got policy {obs.policy.shape}, critic {obs.critic.shape}, state {obs.state.shape}"
        )
    launch(_pack_observations, d.joint_q.shape[0], m, obs, d)
