"""Joint-position actions and the PD loop that tracks them.

Canonical joint order (LF, RF, LH, RH × HAA, HFE, KFE) on the action side; Newton's columns of
``joint_q`` / ``joint_qd`` / ``joint_f`` on the simulation side, mapped by ``q_index`` /
``qd_index`` (int32, shape (12,)).
"""

import warp as wp

NUM_JOINTS = 12


@wp.kernel
def _action_to_target(
    # Model:
    q_nom: wp.array(dtype=wp.float32),
    action_scale: wp.float32,
    # Data in:
    actions_in: wp.array2d(dtype=wp.float32),
    # Data out:
    q_target_out: wp.array2d(dtype=wp.float32),
):
    w = wp.tid()
    for j in range(NUM_JOINTS):
        q_target_out[w, j] = q_nom[j] + action_scale * actions_in[w, j]


def action_to_target(
    actions: wp.array2d(dtype=wp.float32),
    q_nom: wp.array(dtype=wp.float32),
    action_scale: float,
    q_target: wp.array2d(dtype=wp.float32),
) -> None:
    """Joint-position targets ``q_target = q_nom + action_scale · actions``.

    Args:
        actions: (world_count, 12) float32 [-], policy actions, canonical joint order.
        q_nom: (12,) float32 [rad], nominal joint angles, canonical order.
        action_scale: [rad] joint offset per unit action.
        q_target: out, (world_count, 12) float32 [rad], canonical order.
    """
    wp.launch(
        _action_to_target,
        dim=actions.shape[0],
        inputs=[q_nom, action_scale, actions],
        outputs=[q_target],
        device=actions.device,
    )


@wp.kernel
def _pd_torques(
    # Model:
    q_index: wp.array(dtype=wp.int32),
    qd_index: wp.array(dtype=wp.int32),
    kp: wp.float32,
    kd: wp.float32,
    effort_limit: wp.float32,
    # Data in:
    joint_q_in: wp.array2d(dtype=wp.float32),
    joint_qd_in: wp.array2d(dtype=wp.float32),
    q_target_in: wp.array2d(dtype=wp.float32),
    # Data out:
    joint_f_out: wp.array2d(dtype=wp.float32),
    tau_out: wp.array2d(dtype=wp.float32),
):
    w = wp.tid()
    # Every column the PD loop does not drive (the free joint's wrench) is cleared, so a stale
    # force can never linger there.
    for c in range(joint_f_out.shape[1]):
        joint_f_out[w, c] = 0.0
    for j in range(NUM_JOINTS):
        qi = q_index[j]
        qdi = qd_index[j]
        t = kp * (q_target_in[w, j] - joint_q_in[w, qi]) - kd * joint_qd_in[w, qdi]
        t = wp.clamp(t, -effort_limit, effort_limit)
        joint_f_out[w, qdi] = t
        tau_out[w, j] = t


def pd_torques(
    joint_q: wp.array2d(dtype=wp.float32),
    joint_qd: wp.array2d(dtype=wp.float32),
    q_target: wp.array2d(dtype=wp.float32),
    q_index: wp.array(dtype=wp.int32),
    qd_index: wp.array(dtype=wp.int32),
    kp: float,
    kd: float,
    effort_limit: float,
    joint_f: wp.array2d(dtype=wp.float32),
    tau: wp.array2d(dtype=wp.float32),
) -> None:
    """Joint torques ``τ = clip(kp (q* − q) − kd q̇, ±effort_limit)``.

    Args:
        joint_q: (world_count, 19) float32, Newton joint coordinates (base pose, then joints [rad]).
        joint_qd: (world_count, 18) float32, Newton joint velocities (free joint, then joints [rad/s]).
        q_target: (world_count, 12) float32 [rad], canonical order.
        q_index: (12,) int32, column of canonical joint j in ``joint_q``.
        qd_index: (12,) int32, column of canonical joint j in ``joint_qd`` / ``joint_f``.
        kp: [N·m/rad] stiffness.
        kd: [N·m·s/rad] damping.
        effort_limit: [N·m] symmetric torque clip.
        joint_f: out, (world_count, 18) float32 [N, N·m], the 12 joint columns get τ, all other
            columns (the free joint) 0.
        tau: out, (world_count, 12) float32 [N·m], τ in canonical order (for the energy reward).
    """
    wp.launch(
        _pd_torques,
        dim=joint_q.shape[0],
        inputs=[q_index, qd_index, kp, kd, effort_limit, joint_q, joint_qd, q_target],
        outputs=[joint_f, tau],
        device=joint_q.device,
    )
