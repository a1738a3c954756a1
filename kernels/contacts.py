"""The scene's reductions after a substep: contact forces per contact group and the solver's overflow bits.

Unlike the env's kernels these read Newton's and MuJoCo Warp's own arrays (a contact sensor's rows, the
solver's overflow observable), which the scene passes to the launchers directly.
"""

import warp as wp

from kernels.layout import CONTACT_GROUPS


@wp.kernel
def _group_normal_force(
    total_force_in: wp.array(dtype=wp.vec3),
    friction_force_in: wp.array(dtype=wp.vec3),
    group_start_in: wp.array(dtype=wp.int32),
    contact_force_out: wp.array2d(dtype=wp.float32),
):
    w, g = wp.tid()
    k = w * CONTACT_GROUPS + g
    acc = float(0.0)
    for r in range(group_start_in[k], group_start_in[k + 1]):
        acc += wp.length(total_force_in[r] - friction_force_in[r])
    contact_force_out[w, g] = acc


def group_normal_force(total_force: wp.array, friction_force: wp.array, group_start: wp.array,
                       contact_force: wp.array) -> None:
    """Net normal contact force of each (world, contact group): the sum over the group's sensed shapes of
    ‖total − friction‖.

    Args:
        total_force: (sensor rows,) vec3 [N], the world-frame contact force on each sensed shape; rows sorted
            by world, then contact group.
        friction_force: (sensor rows,) vec3 [N], its tangential part.
        group_start: (world_count · CONTACT_GROUPS + 1,) int32, the first sensor row of each (world, group).
        contact_force: out, (world_count, CONTACT_GROUPS) float32 [N].
    """
    wp.launch(_group_normal_force, dim=contact_force.shape, inputs=[total_force, friction_force, group_start],
              outputs=[contact_force], device=contact_force.device)


@wp.kernel
def _accumulate_overflow(
    overflow_in: wp.array(dtype=wp.int32),
    kept_in: wp.int32,
    seen_inout: wp.array(dtype=wp.int32),
):
    w = wp.tid()
    seen_inout[w] = seen_inout[w] | (overflow_in[w] & kept_in)


def accumulate_overflow(overflow: wp.array, kept: int, seen: wp.array) -> None:
    """``seen |= overflow & kept`` per world.

    Args:
        overflow: (world_count,) int32, the last substep's bitmask of ``SolverMuJoCo.OverflowBits``.
        kept: the bits to keep.
        seen: in/out, (world_count,) int32, the bits seen since construction.
    """
    wp.launch(_accumulate_overflow, dim=seen.shape[0], inputs=[overflow, kept, seen], device=seen.device)
