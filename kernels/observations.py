"""Observation layouts and the kernel that packs them.

The layouts are named ``(field, width)`` tuples shared with the torch side: :func:`slices` turns
one into column slices, :func:`with_skill` appends the skill ``z``. Every row of ``policy`` and
``critic`` ends with the skill; ``state`` (what the encoder φ sees) has none.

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
pose, the quaternion is sign-canonicalised to w ≥ 0, ``base_pos`` is relative to the world's
origin (x, y, 0) so that world spacing never leaks into φ, ``base_height`` is the base origin's
world z (flat ground), ``feet_contact`` is 1 where a foot sphere's force exceeds the threshold.

Two launchers: :func:`pack_state` (``state`` and projected gravity of the post-physics,
pre-reset s', for the encoder transition and the rewards) and :func:`pack_observations`
(everything, after the reset, for the next observation). Both write ``state`` through one
function, so the two can never disagree.
"""

import warp as wp

Fields = tuple[tuple[str, int], ...]

POLICY_FIELDS: Fields = (
    ("base_lin_vel", 3),
    ("base_ang_vel", 3),
    ("base_quat", 4),
    ("joint_pos", 12),
    ("joint_vel", 12),
    ("actions", 12),
)
CRITIC_FIELDS: Fields = POLICY_FIELDS + (("base_height", 1), ("feet_contact", 4))
STATE_FIELDS: Fields = (
    ("base_pos", 3),
    ("base_lin_vel", 3),
    ("base_ang_vel", 3),
    ("base_quat", 4),
    ("joint_pos", 12),
    ("joint_vel", 12),
)
SKILL_FIELD = "skill"

# Columns of the contact groups in ``contact_force`` (see docs/ARCHITECTURE.md).
FOOT_GROUP_START = 13
NUM_FEET = 4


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


def with_skill(fields: Fields, skill_dim: int) -> Fields:
    """The layout followed by the skill ``z`` of ``skill_dim`` columns."""
    if skill_dim <= 0:
        raise ValueError(f"skill_dim must be > 0, got {skill_dim}")
    return fields + ((SKILL_FIELD, skill_dim),)


POLICY_DIM = size(POLICY_FIELDS)
CRITIC_DIM = size(CRITIC_FIELDS)
STATE_DIM = size(STATE_FIELDS)

_P = slices(POLICY_FIELDS)
_C = slices(CRITIC_FIELDS)
_S = slices(STATE_FIELDS)
_P_LIN = wp.constant(_P["base_lin_vel"].start)
_P_ANG = wp.constant(_P["base_ang_vel"].start)
_P_QUAT = wp.constant(_P["base_quat"].start)
_P_JPOS = wp.constant(_P["joint_pos"].start)
_P_JVEL = wp.constant(_P["joint_vel"].start)
_P_ACT = wp.constant(_P["actions"].start)
_P_END = wp.constant(POLICY_DIM)
_C_HEIGHT = wp.constant(_C["base_height"].start)
_C_FEET = wp.constant(_C["feet_contact"].start)
_C_END = wp.constant(CRITIC_DIM)
_S_POS = wp.constant(_S["base_pos"].start)
_S_LIN = wp.constant(_S["base_lin_vel"].start)
_S_ANG = wp.constant(_S["base_ang_vel"].start)
_S_QUAT = wp.constant(_S["base_quat"].start)
_S_JPOS = wp.constant(_S["joint_pos"].start)
_S_JVEL = wp.constant(_S["joint_vel"].start)
_FOOT0 = wp.constant(FOOT_GROUP_START)
_NUM_JOINTS = wp.constant(12)
_NUM_FEET = wp.constant(NUM_FEET)


@wp.func
def base_velocity_in_base_frame(rot: wp.quat, v_com_world: wp.vec3, omega_world: wp.vec3, base_com: wp.vec3):
    """Base twist in the base frame from Newton's free-joint velocities.

    Args:
        rot: base orientation (x, y, z, w), base → world (``joint_q[3:7]``).
        v_com_world: [m/s] base COM velocity in the world frame (``joint_qd[0:3]``).
        omega_world: [rad/s] base angular velocity in the world frame (``joint_qd[3:6]``).
        base_com: [m] base COM in the base frame (``Model.body_com`` of the base).

    Returns:
        ([m/s] velocity of the base frame origin, [rad/s] angular velocity), both in the base frame.
    """
    omega_b = wp.quat_rotate_inv(rot, omega_world)
    v_b = wp.quat_rotate_inv(rot, v_com_world) - wp.cross(omega_b, base_com)
    return v_b, omega_b


@wp.func
def _base_state(
    joint_q: wp.array2d(dtype=wp.float32), joint_qd: wp.array2d(dtype=wp.float32), w: int, base_com: wp.vec3
):
    """(orientation with w ≥ 0, base-frame origin velocity, base-frame angular velocity, base-frame gravity)."""
    rot = wp.quat(joint_q[w, 3], joint_q[w, 4], joint_q[w, 5], joint_q[w, 6])
    v_com = wp.vec3(joint_qd[w, 0], joint_qd[w, 1], joint_qd[w, 2])
    omega = wp.vec3(joint_qd[w, 3], joint_qd[w, 4], joint_qd[w, 5])
    v_b, omega_b = base_velocity_in_base_frame(rot, v_com, omega, base_com)
    g_b = wp.quat_rotate_inv(rot, wp.vec3(0.0, 0.0, -1.0))
    # q and −q are the same attitude; φ and the policy only ever see the w ≥ 0 cover.
    if rot[3] < 0.0:
        rot = -rot
    return rot, v_b, omega_b, g_b


@wp.func
def _write_state(
    joint_q: wp.array2d(dtype=wp.float32),
    joint_qd: wp.array2d(dtype=wp.float32),
    q_index: wp.array(dtype=wp.int32),
    qd_index: wp.array(dtype=wp.int32),
    q_nom: wp.array(dtype=wp.float32),
    origin_xy: wp.array2d(dtype=wp.float32),
    w: int,
    rot: wp.quat,
    v_b: wp.vec3,
    omega_b: wp.vec3,
    g_b: wp.vec3,
    state: wp.array2d(dtype=wp.float32),
    projected_gravity: wp.array2d(dtype=wp.float32),
):
    state[w, _S_POS + 0] = joint_q[w, 0] - origin_xy[w, 0]
    state[w, _S_POS + 1] = joint_q[w, 1] - origin_xy[w, 1]
    state[w, _S_POS + 2] = joint_q[w, 2]
    for k in range(3):
        state[w, _S_LIN + k] = v_b[k]
        state[w, _S_ANG + k] = omega_b[k]
        projected_gravity[w, k] = g_b[k]
    for k in range(4):
        state[w, _S_QUAT + k] = rot[k]
    for j in range(_NUM_JOINTS):
        state[w, _S_JPOS + j] = joint_q[w, q_index[j]] - q_nom[j]
        state[w, _S_JVEL + j] = joint_qd[w, qd_index[j]]


@wp.kernel
def _pack_state(
    # Model:
    q_index: wp.array(dtype=wp.int32),
    qd_index: wp.array(dtype=wp.int32),
    q_nom: wp.array(dtype=wp.float32),
    base_com: wp.vec3,
    # Data in:
    joint_q_in: wp.array2d(dtype=wp.float32),
    joint_qd_in: wp.array2d(dtype=wp.float32),
    origin_xy_in: wp.array2d(dtype=wp.float32),
    # Data out:
    state_out: wp.array2d(dtype=wp.float32),
    projected_gravity_out: wp.array2d(dtype=wp.float32),
):
    w = wp.tid()
    rot, v_b, omega_b, g_b = _base_state(joint_q_in, joint_qd_in, w, base_com)
    _write_state(
        joint_q_in, joint_qd_in, q_index, qd_index, q_nom, origin_xy_in, w, rot, v_b, omega_b, g_b,
        state_out, projected_gravity_out,
    )


def pack_state(
    joint_q: wp.array2d(dtype=wp.float32),
    joint_qd: wp.array2d(dtype=wp.float32),
    q_index: wp.array(dtype=wp.int32),
    qd_index: wp.array(dtype=wp.int32),
    q_nom: wp.array(dtype=wp.float32),
    base_com: wp.vec3,
    origin_xy: wp.array2d(dtype=wp.float32),
    state: wp.array2d(dtype=wp.float32),
    projected_gravity: wp.array2d(dtype=wp.float32),
) -> None:
    """The state row and projected gravity alone, for the post-physics, pre-reset state s'.

    Same values as :func:`pack_observations` writes to ``state`` / ``projected_gravity``; use it
    before rewards and resets (the transition's s' and the orientation reward), and
    :func:`pack_observations` after the reset for the next observation.

    Args:
        joint_q: (world_count, 19) float32, Newton joint coordinates [m, -, rad].
        joint_qd: (world_count, 18) float32, Newton joint velocities [m/s, rad/s] (see module doc).
        q_index: (12,) int32, column of canonical joint j in ``joint_q``.
        qd_index: (12,) int32, column of canonical joint j in ``joint_qd``.
        q_nom: (12,) float32 [rad], nominal joint angles, canonical order.
        base_com: [m] base COM in the base body frame.
        origin_xy: (world_count, 2) float32 [m], each world's origin in the world frame.
        state: out, (world_count, STATE_DIM) float32, ``STATE_FIELDS``.
        projected_gravity: out, (world_count, 3) float32 [-], unit gravity direction in the base frame.
    """
    if state.shape[1] != STATE_DIM:
        raise ValueError(f"state buffer must be (·, {STATE_DIM}), got {state.shape}")
    wp.launch(
        _pack_state,
        dim=joint_q.shape[0],
        inputs=[q_index, qd_index, q_nom, base_com, joint_q, joint_qd, origin_xy],
        outputs=[state, projected_gravity],
        device=joint_q.device,
    )


@wp.func
def _put(policy: wp.array2d(dtype=wp.float32), critic: wp.array2d(dtype=wp.float32), w: int, col: int, x: float):
    # The critic repeats the policy's proprioception in the same columns.
    policy[w, col] = x
    critic[w, col] = x


@wp.kernel
def _pack_observations(
    # Model:
    q_index: wp.array(dtype=wp.int32),
    qd_index: wp.array(dtype=wp.int32),
    q_nom: wp.array(dtype=wp.float32),
    base_com: wp.vec3,
    contact_threshold: wp.float32,
    # Data in:
    joint_q_in: wp.array2d(dtype=wp.float32),
    joint_qd_in: wp.array2d(dtype=wp.float32),
    actions_in: wp.array2d(dtype=wp.float32),
    contact_force_in: wp.array2d(dtype=wp.float32),
    origin_xy_in: wp.array2d(dtype=wp.float32),
    skill_in: wp.array2d(dtype=wp.float32),
    # Data out:
    policy_out: wp.array2d(dtype=wp.float32),
    critic_out: wp.array2d(dtype=wp.float32),
    state_out: wp.array2d(dtype=wp.float32),
    projected_gravity_out: wp.array2d(dtype=wp.float32),
    base_lin_vel_out: wp.array2d(dtype=wp.float32),
    base_ang_vel_out: wp.array2d(dtype=wp.float32),
):
    w = wp.tid()
    rot, v_b, omega_b, g_b = _base_state(joint_q_in, joint_qd_in, w, base_com)
    _write_state(
        joint_q_in, joint_qd_in, q_index, qd_index, q_nom, origin_xy_in, w, rot, v_b, omega_b, g_b,
        state_out, projected_gravity_out,
    )

    for k in range(3):
        _put(policy_out, critic_out, w, _P_LIN + k, v_b[k])
        _put(policy_out, critic_out, w, _P_ANG + k, omega_b[k])
        base_lin_vel_out[w, k] = v_b[k]
        base_ang_vel_out[w, k] = omega_b[k]
    for k in range(4):
        _put(policy_out, critic_out, w, _P_QUAT + k, rot[k])
    for j in range(_NUM_JOINTS):
        _put(policy_out, critic_out, w, _P_JPOS + j, joint_q_in[w, q_index[j]] - q_nom[j])
        _put(policy_out, critic_out, w, _P_JVEL + j, joint_qd_in[w, qd_index[j]])
        _put(policy_out, critic_out, w, _P_ACT + j, actions_in[w, j])

    critic_out[w, _C_HEIGHT] = joint_q_in[w, 2]
    for f in range(_NUM_FEET):
        in_contact = 0.0
        if contact_force_in[w, _FOOT0 + f] > contact_threshold:
            in_contact = 1.0
        critic_out[w, _C_FEET + f] = in_contact

    for k in range(skill_in.shape[1]):
        policy_out[w, _P_END + k] = skill_in[w, k]
        critic_out[w, _C_END + k] = skill_in[w, k]


def pack_observations(
    joint_q: wp.array2d(dtype=wp.float32),
    joint_qd: wp.array2d(dtype=wp.float32),
    q_index: wp.array(dtype=wp.int32),
    qd_index: wp.array(dtype=wp.int32),
    q_nom: wp.array(dtype=wp.float32),
    base_com: wp.vec3,
    actions: wp.array2d(dtype=wp.float32),
    contact_force: wp.array2d(dtype=wp.float32),
    contact_threshold: float,
    origin_xy: wp.array2d(dtype=wp.float32),
    skill: wp.array2d(dtype=wp.float32),
    policy: wp.array2d(dtype=wp.float32),
    critic: wp.array2d(dtype=wp.float32),
    state: wp.array2d(dtype=wp.float32),
    projected_gravity: wp.array2d(dtype=wp.float32),
    base_lin_vel: wp.array2d(dtype=wp.float32),
    base_ang_vel: wp.array2d(dtype=wp.float32),
) -> None:
    """Fill the policy, critic and state observations and the base quantities rewards use.

    Args:
        joint_q: (world_count, 19) float32, Newton joint coordinates [m, -, rad].
        joint_qd: (world_count, 18) float32, Newton joint velocities [m/s, rad/s] (see module doc).
        q_index: (12,) int32, column of canonical joint j in ``joint_q``.
        qd_index: (12,) int32, column of canonical joint j in ``joint_qd``.
        q_nom: (12,) float32 [rad], nominal joint angles, canonical order.
        base_com: [m] base COM in the base body frame.
        actions: (world_count, 12) float32 [-], the actions applied this step.
        contact_force: (world_count, 17) float32 [N], contact-group forces.
        contact_threshold: [N] a foot touches the ground above this force.
        origin_xy: (world_count, 2) float32 [m], each world's origin in the world frame.
        skill: (world_count, d) float32 [-], the skill z.
        policy: out, (world_count, POLICY_DIM + d) float32, ``with_skill(POLICY_FIELDS, d)``.
        critic: out, (world_count, CRITIC_DIM + d) float32, ``with_skill(CRITIC_FIELDS, d)``.
        state: out, (world_count, STATE_DIM) float32, ``STATE_FIELDS``.
        projected_gravity: out, (world_count, 3) float32 [-], unit gravity direction in the base frame.
        base_lin_vel: out, (world_count, 3) float32 [m/s], base origin velocity, base frame.
        base_ang_vel: out, (world_count, 3) float32 [rad/s], base angular velocity, base frame.
    """
    d = skill.shape[1]
    if policy.shape[1] != POLICY_DIM + d or critic.shape[1] != CRITIC_DIM + d or state.shape[1] != STATE_DIM:
        raise ValueError(
            f"observation buffers must be (·, {POLICY_DIM}+{d}), (·, {CRITIC_DIM}+{d}), (·, {STATE_DIM}); "
            f"got policy {policy.shape}, critic {critic.shape}, state {state.shape}"
        )
    wp.launch(
        _pack_observations,
        dim=joint_q.shape[0],
        inputs=[
            q_index,
            qd_index,
            q_nom,
            base_com,
            contact_threshold,
            joint_q,
            joint_qd,
            actions,
            contact_force,
            origin_xy,
            skill,
        ],
        outputs=[policy, critic, state, projected_gravity, base_lin_vel, base_ang_vel],
        device=joint_q.device,
    )
