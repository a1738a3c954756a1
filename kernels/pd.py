"""Joint-position actions and the PD loop that tracks them.

Canonical joint order on the action side; Newton's columns of ``joint_q`` / ``joint_qd`` /
``joint_f`` on the simulation side, mapped by ``m.q_index`` / ``m.qd_index``.
"""

import warp as wp

from kernels.constants import RunConstants, launch
from kernels.layout import NUM_JOINTS


@wp.kernel
def _action_to_target(
    m: RunConstants,
    actions_in: wp.array2d(dtype=wp.float32),
    q_target_out: wp.array2d(dtype=wp.float32),
):
    w = wp.tid()
    for j in range(NUM_JOINTS):
        q_target_out[w, j] = m.q_nom[j] + m.action_scale * actions_in[w, j]


def action_to_target(m: RunConstants, d) -> None:
    """Joint-position targets ``q_target = q_nom + action_scale · actions``.

    Args:
        m: the run's constants.
        d: the env's :class:`kernels.data.Data` (reads ``actions``; writes ``q_target``).
    """
    launch(_action_to_target, d.actions.shape[0], m, d)


@wp.kernel
def _pd_torques(
    m: RunConstants,
    joint_q_in: wp.array2d(dtype=wp.float32),
    joint_qd_in: wp.array2d(dtype=wp.float32),
    q_target_in: wp.array2d(dtype=wp.float32),
    joint_f_out: wp.array2d(dtype=wp.float32),
    tau_out: wp.array2d(dtype=wp.float32),
):
    w = wp.tid()
    # Every column the PD loop does not drive (the free joint's wrench) is cleared, so a stale
    # force can never linger there.
    for c in range(joint_f_out.shape[1]):
        joint_f_out[w, c] = 0.0
    for j in range(NUM_JOINTS):
        qi = m.q_index[j]
        qdi = m.qd_index[j]
        qd = joint_qd_in[w, qdi]
        t = m.kp * (q_target_in[w, j] - joint_q_in[w, qi]) - m.kd * qd
        # The DC motor's torque-speed curve (Isaac Lab's DCMotor._clip_effort). An infinite velocity
        # limit makes qd / limit 0, so the same lines give the ideal drive's flat ±effort_limit.
        speed = qd / m.motor_velocity_limit[j]
        hi = wp.clamp(m.saturation_effort[j] * (1.0 - speed), 0.0, m.effort_limit[j])
        lo = wp.clamp(m.saturation_effort[j] * (-1.0 - speed), -m.effort_limit[j], 0.0)
        t = wp.clamp(t, lo, hi)
        joint_f_out[w, qdi] = t
        tau_out[w, j] = t


def pd_torques(m: RunConstants, d) -> None:
    """Joint torques ``τ = clip(kp (q* − q) − kd q̇, τ_min(q̇), τ_max(q̇))``, a DC motor's limits:

    ``τ_max = clip(τ_sat (1 − q̇/q̇_max), 0, τ_lim)``, ``τ_min = clip(τ_sat (−1 − q̇/q̇_max), −τ_lim, 0)``
    with joint j's τ_sat = ``m.saturation_effort[j]``, τ_lim = ``m.effort_limit[j]``, q̇_max = ``m.motor_velocity_limit[j]``.
    Beyond ±q̇_max the motor can only brake. q̇_max = inf is the ideal drive, τ ∈ [−τ_lim, τ_lim].

    Args:
        m: the run's constants.
        d: the env's :class:`kernels.data.Data` (reads ``joint_q``, ``joint_qd``, ``q_target``; writes ``joint_f``,
            τ in the joint columns and 0 in the free joint's, and ``tau``, τ for the energy reward).
    """
    launch(_pd_torques, d.joint_q.shape[0], m, d)
