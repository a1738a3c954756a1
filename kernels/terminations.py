"""Episode ends: time-outs, base contact, and worlds whose state went non-finite.

``reset_mask`` is ``wp.bool`` so that ``wp.to_torch`` gives a ``torch.bool`` view directly and
``SolverMuJoCo.reset(state, world_mask)`` takes it as is. ``time_out`` is set only for worlds
that ran out of time *without* terminating, so rsl-rl bootstraps exactly the truncated episodes.
"""

import warp as wp

from kernels.constants import RunConstants, launch
from kernels.layout import BASE_GROUP


@wp.kernel
def _compute_terminations(
    m: RunConstants,
    joint_q_in: wp.array2d(dtype=wp.float32),
    joint_qd_in: wp.array2d(dtype=wp.float32),
    contact_force_in: wp.array2d(dtype=wp.float32),
    episode_length_inout: wp.array(dtype=wp.int32),
    nonfinite_count_inout: wp.array(dtype=wp.int32),
    done_out: wp.array(dtype=wp.float32),
    time_out_out: wp.array(dtype=wp.float32),
    reset_mask_out: wp.array(dtype=wp.bool),
):
    w = wp.tid()
    length = episode_length_inout[w] + 1
    episode_length_inout[w] = length

    non_finite = int(0)
    for c in range(joint_q_in.shape[1]):
        if not wp.isfinite(joint_q_in[w, c]):
            non_finite += 1
    for c in range(joint_qd_in.shape[1]):
        if not wp.isfinite(joint_qd_in[w, c]):
            non_finite += 1
    terminated = non_finite > 0
    if terminated:
        wp.atomic_add(nonfinite_count_inout, 0, 1)
    if m.terminate_on_base_contact and contact_force_in[w, BASE_GROUP] > m.contact_threshold:
        terminated = True
    timed_out = length >= m.max_episode_length and not terminated

    done = 0.0
    if terminated or timed_out:
        done = 1.0
    time_out = 0.0
    if timed_out:
        time_out = 1.0
    done_out[w] = done
    time_out_out[w] = time_out
    reset_mask_out[w] = terminated or timed_out


def compute_terminations(m: RunConstants, d) -> None:
    """Advance episode lengths and decide which worlds end this step.

    Args:
        m: the run's constants.
        d: the env's :class:`kernels.data.Data` (reads ``joint_q``, ``joint_qd``, ``contact_force``; increments
            ``episode_length``; adds the worlds that went non-finite, which terminate, to ``nonfinite_count``;
            writes ``done``, ``time_out``, ``reset_mask``).
    """
    launch(_compute_terminations, d.joint_q.shape[0], m, d)
