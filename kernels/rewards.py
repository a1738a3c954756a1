"""The extrinsic reward terms of the paper's appendix table ("Extrinsic reward terms").

Every column of ``terms`` is ``weight · raw`` where ``weight`` is the caller's magnitude × the
policy step dt (:func:`weight_vector`) and ``raw`` carries the sign, so undesirable behaviour
always lowers the reward. The table writes some terms as negated objectives with negative
weights; read here as:

* ``collisions``: −(number of base, hip, thigh and shank groups in contact) — a count, not an
  indicator, of the 13 non-foot groups (legged_gym sums its per-body indicators the same way).
* ``feet_air_time``: Σ_feet (t_air − target) over the feet touching down this step (legged_gym):
  positive for steps longer than the target, negative for shorter ones. ``t_air`` counts the
  steps a foot spent off the ground including the touchdown step. Departures from legged_gym: no
  contact filtering over two steps (MuJoCo contacts do not flicker like PhysX mesh contacts)
  and no gating by a command norm (there is no command; the skill drives the motion).
* ``joint_vel_limits``: −Σ min(max(|q̇| − q̇_lim, 0), cap), the cap ``joint_vel_excess_max``. Two readings:
  Isaac Lab's ``joint_vel_limits`` and legged_gym's ``_reward_dof_vel_limits`` cap each joint at 1 rad/s, so
  one flailing joint cannot outweigh the rest (the config's default); the paper's table writes the excess
  uncapped (cap inf, the config's 0).
* ``joint_acc``: −‖(q̇ − q̇_prev)/dt‖².
* ``action_rate``: −‖a_t − a_{t−1}‖².
* ``energy``: −Σ|q̇ · τ|, with τ of the last PD substep.
* ``nominal_joint_pos``: −‖q − q_nom‖².
* ``orientation``: −‖g_xy‖², g the gravity direction in the base frame.
* ``base_height``: −(p_z − target)², p_z the base origin's world height.

Bookkeeping done by the kernel (the caller must not): ``feet_air_time`` is advanced and cleared
on contact, ``prev_actions`` ← actions and ``prev_joint_vel`` ← q̇ after use; the reset kernel
zeroes all three. A term whose weight is 0 is not evaluated (0, never 0 · NaN), and a non-finite
term scores 0 so one diverged world cannot poison a PPO batch; terminations counts and resets it.
"""

import warp as wp

from kernels.constants import RunConstants, launch
from kernels.layout import FOOT_GROUP0, NUM_JOINTS, NUM_LEGS

TERMS: tuple[str, ...] = (
    "collisions",
    "feet_air_time",
    "joint_vel_limits",
    "joint_acc",
    "action_rate",
    "energy",
    "nominal_joint_pos",
    "orientation",
    "base_height",
)
NUM_TERMS = wp.constant(len(TERMS))

_COLLISIONS = wp.constant(TERMS.index("collisions"))
_FEET_AIR_TIME = wp.constant(TERMS.index("feet_air_time"))
_JOINT_VEL_LIMITS = wp.constant(TERMS.index("joint_vel_limits"))
_JOINT_ACC = wp.constant(TERMS.index("joint_acc"))
_ACTION_RATE = wp.constant(TERMS.index("action_rate"))
_ENERGY = wp.constant(TERMS.index("energy"))
_NOMINAL_JOINT_POS = wp.constant(TERMS.index("nominal_joint_pos"))
_ORIENTATION = wp.constant(TERMS.index("orientation"))
_BASE_HEIGHT = wp.constant(TERMS.index("base_height"))


def weight_vector(names: tuple[str, ...], magnitudes: tuple[float, ...], dt: float) -> list[float]:
    """Per-``TERMS`` weights (magnitude × dt), 0 for the terms not named.

    Args:
        names: active term names, each in ``TERMS``.
        magnitudes: one non-negative weight magnitude per name.
        dt: [s] policy step.
    """
    if len(names) != len(magnitudes):
        raise ValueError(f"reward terms and weights differ in length: {len(names)} vs {len(magnitudes)}")
    out = [0.0] * NUM_TERMS
    for name, m in zip(names, magnitudes):
        if name not in TERMS:
            raise ValueError(f"unknown reward term {name!r}; known: {', '.join(TERMS)}")
        if m < 0:
            raise ValueError(f"reward weight of {name!r} must be a magnitude (>= 0), got {m}")
        out[TERMS.index(name)] = float(m) * dt
    return out


@wp.func
def _score(weight: float, raw: float) -> float:
    if weight == 0.0 or not wp.isfinite(raw):
        return 0.0
    return weight * raw


@wp.kernel
def _compute_rewards(
    m: RunConstants,
    joint_q_in: wp.array2d(dtype=wp.float32),
    joint_qd_in: wp.array2d(dtype=wp.float32),
    actions_in: wp.array2d(dtype=wp.float32),
    tau_in: wp.array2d(dtype=wp.float32),
    projected_gravity_in: wp.array2d(dtype=wp.float32),
    contact_force_in: wp.array2d(dtype=wp.float32),
    feet_air_time_inout: wp.array2d(dtype=wp.float32),
    prev_actions_inout: wp.array2d(dtype=wp.float32),
    prev_joint_vel_inout: wp.array2d(dtype=wp.float32),
    episode_sums_inout: wp.array2d(dtype=wp.float32),
    terms_out: wp.array2d(dtype=wp.float32),
    reward_out: wp.array(dtype=wp.float32),
):
    w = wp.tid()
    dt = m.dt
    threshold = m.contact_threshold

    collisions = float(0.0)
    for g in range(FOOT_GROUP0):
        if contact_force_in[w, g] > threshold:
            collisions += 1.0

    air = float(0.0)
    for f in range(NUM_LEGS):
        airborne = feet_air_time_inout[w, f]
        t = airborne + dt
        if contact_force_in[w, FOOT_GROUP0 + f] > threshold:
            # Contact after at least one step in the air is a touchdown.
            if airborne > 0.0:
                air += t - m.air_time_target
            t = 0.0
        feet_air_time_inout[w, f] = t

    vel_excess = float(0.0)
    acc_sq = float(0.0)
    rate_sq = float(0.0)
    power = float(0.0)
    nominal_sq = float(0.0)
    for j in range(NUM_JOINTS):
        qd = joint_qd_in[w, m.qd_index[j]]
        vel_excess += wp.min(wp.max(wp.abs(qd) - m.joint_vel_limit, 0.0), m.joint_vel_excess_max)
        acc = (qd - prev_joint_vel_inout[w, j]) / dt
        acc_sq += acc * acc
        da = actions_in[w, j] - prev_actions_inout[w, j]
        rate_sq += da * da
        power += wp.abs(qd * tau_in[w, j])
        dq = joint_q_in[w, m.q_index[j]] - m.q_nom[j]
        nominal_sq += dq * dq
        prev_joint_vel_inout[w, j] = qd
        prev_actions_inout[w, j] = actions_in[w, j]

    gx = projected_gravity_in[w, 0]
    gy = projected_gravity_in[w, 1]
    dz = joint_q_in[w, 2] - m.base_height_target

    raw = wp.vector(dtype=wp.float32, length=NUM_TERMS)
    raw[_COLLISIONS] = -collisions
    raw[_FEET_AIR_TIME] = air
    raw[_JOINT_VEL_LIMITS] = -vel_excess
    raw[_JOINT_ACC] = -acc_sq
    raw[_ACTION_RATE] = -rate_sq
    raw[_ENERGY] = -power
    raw[_NOMINAL_JOINT_POS] = -nominal_sq
    raw[_ORIENTATION] = -(gx * gx + gy * gy)
    raw[_BASE_HEIGHT] = -(dz * dz)

    total = float(0.0)
    for k in range(NUM_TERMS):
        r = _score(m.weights[k], raw[k])
        terms_out[w, k] = r
        episode_sums_inout[w, k] = episode_sums_inout[w, k] + r
        total += r
    reward_out[w] = total


def compute_rewards(m: RunConstants, d) -> None:
    """Weighted reward terms of one policy step, their sum, and the episode sums.

    Args:
        m: the run's constants (``m.weights`` one entry per ``TERMS``).
        d: the env's :class:`kernels.data.Data` (reads ``joint_q``, ``joint_qd``, ``actions``, ``tau``,
            ``projected_gravity``, ``contact_force``; advances ``feet_air_time``, ``prev_actions``, ``prev_joint_vel``,
            ``episode_sums``; writes ``terms``, ``reward``).
    """
    if m.weights.shape[0] != NUM_TERMS:
        raise ValueError(f"weights must have {NUM_TERMS} entries (one per TERMS), got {m.weights.shape[0]}")
    launch(_compute_rewards, d.joint_q.shape[0], m, d)
