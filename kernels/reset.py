"""Masked, seeded reset of the worlds that are done — no host index lists, graph-capturable.

Randomness: world w's k-th reset draws from ``wp.rand_init(seed, w + world_count · k)``, where k
is that world's own reset counter (``reset_count``, incremented by the kernel). A world's spawn
therefore depends only on (seed, w, k): the same for every run and independent of which other
worlds reset alongside it.

The kernel writes Newton's joint coordinates only; the caller still runs forward kinematics and
``SolverMuJoCo.reset(state, reset_mask)`` (or the solver's equivalent) for the masked worlds.
"""

import warp as wp

from kernels.constants import RunConstants, launch
from kernels.layout import NUM_JOINTS


@wp.kernel
def _reset_worlds(
    m: RunConstants,
    reset_mask_in: wp.array(dtype=wp.bool),
    reset_count_inout: wp.array(dtype=wp.int32),
    joint_q_out: wp.array2d(dtype=wp.float32),
    joint_qd_out: wp.array2d(dtype=wp.float32),
    episode_length_out: wp.array(dtype=wp.int32),
    actions_out: wp.array2d(dtype=wp.float32),
    prev_actions_out: wp.array2d(dtype=wp.float32),
    prev_joint_vel_out: wp.array2d(dtype=wp.float32),
    feet_air_time_out: wp.array2d(dtype=wp.float32),
    episode_sums_out: wp.array2d(dtype=wp.float32),
    spawn_xy_out: wp.array2d(dtype=wp.float32),
):
    w = wp.tid()
    if not reset_mask_in[w]:
        return
    k = reset_count_inout[w]
    reset_count_inout[w] = k + 1
    rng = wp.rand_init(m.seed, w + joint_q_out.shape[0] * k)

    x = wp.randf(rng, -m.spawn_xy_range, m.spawn_xy_range)
    y = wp.randf(rng, -m.spawn_xy_range, m.spawn_xy_range)
    half_yaw = 0.5 * wp.randf(rng, -m.spawn_yaw_range, m.spawn_yaw_range)
    joint_q_out[w, 0] = x
    joint_q_out[w, 1] = y
    joint_q_out[w, 2] = m.spawn_height
    joint_q_out[w, 3] = 0.0
    joint_q_out[w, 4] = 0.0
    joint_q_out[w, 5] = wp.sin(half_yaw)
    joint_q_out[w, 6] = wp.cos(half_yaw)
    for j in range(NUM_JOINTS):
        joint_q_out[w, m.q_index[j]] = m.q_nom[j] + wp.randf(rng, -m.joint_noise, m.joint_noise)
        actions_out[w, j] = 0.0
        prev_actions_out[w, j] = 0.0
        prev_joint_vel_out[w, j] = 0.0
    for c in range(joint_qd_out.shape[1]):
        joint_qd_out[w, c] = 0.0
    for f in range(feet_air_time_out.shape[1]):
        feet_air_time_out[w, f] = 0.0
    for t in range(episode_sums_out.shape[1]):
        episode_sums_out[w, t] = 0.0
    episode_length_out[w] = 0
    spawn_xy_out[w, 0] = x
    spawn_xy_out[w, 1] = y


def reset_worlds(m: RunConstants, d) -> None:
    """Respawn the masked worlds; every other world's buffers are left untouched.

    A reset world gets base position (U(±spawn_xy_range)², spawn_height), a yaw
    U(±spawn_yaw_range) about world z (so w ≥ 0 for a range ≤ π), joints q_nom + U(±joint_noise),
    zero velocities, and zeroed episode bookkeeping.

    Args:
        m: the run's constants.
        d: the env's :class:`kernels.data.Data` (reads ``reset_mask``; advances ``reset_count``, which starts at
            0; writes ``joint_q``, ``spawn_xy`` and zeroes ``joint_qd``, ``episode_length``, ``actions``,
            ``prev_actions``, ``prev_joint_vel``, ``feet_air_time``, ``episode_sums`` of the masked worlds).
    """
    launch(_reset_worlds, d.joint_q.shape[0], m, d)
