"""The run's constants every kernel reads (``m``), and the launch that binds a kernel's buffers by name.

A kernel of this package takes ``m: RunConstants`` first, then per-world buffers named ``<field>_in``,
``<field>_inout`` and ``<field>_out``, in that order. :func:`launch` takes each from the attribute
``<field>`` of the one source that has it (the env's buffers, an observation set), so an argument list
is written once, in the kernel's signature, and two buffers can never be passed swapped. The shapes,
dtypes and units of the buffers are those of the same-named fields of :class:`kernels.data.Data` and
:class:`kernels.data.Observations`.
"""

import warp as wp


@wp.struct
class RunConstants:
    """Constant for a run: the joint map, the robot, and the settings of control, rewards, episodes, spawns.

    q_index / qd_index: (12,) int32, column of canonical joint j in a ``joint_q`` / ``joint_qd`` row.
    q_nom: (12,) float32 [rad], nominal joint angles, canonical order.
    base_com: [m] base COM in the base body frame.
    action_scale [rad per unit action], kp [N·m/rad], kd [N·m·s/rad]: the PD loop; saturation_effort [N·m],
    effort_limit [N·m], motor_velocity_limit [rad/s] (inf: an ideal drive, clipped at ±effort_limit only):
    (12,) float32 each, canonical order, each joint's drive's torque–speed curve.
    dt: [s] policy step.
    contact_threshold: [N] a contact group touches the ground above this force.
    weights: (len(rewards.TERMS),) float32, ``rewards.weight_vector(...)``: magnitude × dt, 0 = term off.
    base_height_target [m], joint_vel_limit [rad/s], joint_vel_excess_max [rad/s] (cap on one joint's speed
    above the limit; inf: none), air_time_target [s]: of the reward terms.
    max_episode_length: [policy steps] an episode times out when its length reaches this.
    terminate_on_base_contact: end the episode when the base touches the ground.
    unique_quat: the base quaternion of ``state`` and ``policy`` flipped to w ≥ 0; else as integrated.
    seed: of the reset randomisation.
    spawn_height [m], spawn_xy_range [m], spawn_yaw_range [rad], joint_noise [rad]: a reset's base height
    and the half-widths of its uniform xy offset, yaw and noise on the nominal joint angles.
    """

    q_index: wp.array(dtype=wp.int32)
    qd_index: wp.array(dtype=wp.int32)
    q_nom: wp.array(dtype=wp.float32)
    base_com: wp.vec3
    action_scale: wp.float32
    kp: wp.float32
    kd: wp.float32
    saturation_effort: wp.array(dtype=wp.float32)
    effort_limit: wp.array(dtype=wp.float32)
    motor_velocity_limit: wp.array(dtype=wp.float32)
    dt: wp.float32
    contact_threshold: wp.float32
    weights: wp.array(dtype=wp.float32)
    base_height_target: wp.float32
    joint_vel_limit: wp.float32
    joint_vel_excess_max: wp.float32
    air_time_target: wp.float32
    max_episode_length: wp.int32
    terminate_on_base_contact: wp.bool
    unique_quat: wp.bool
    seed: wp.int32
    spawn_height: wp.float32
    spawn_xy_range: wp.float32
    spawn_yaw_range: wp.float32
    joint_noise: wp.float32


_SUFFIXES = ("_inout", "_in", "_out")


_NAMES: dict = {}  # kernel -> _buffer_names(kernel): read once, as the launchers run every step (PD: every substep)


def _buffer_names(kernel) -> tuple[tuple[str, str], ...]:
    """(argument, field) of each buffer argument of ``kernel``, in order (every argument but ``m``)."""
    if kernel in _NAMES:
        return _NAMES[kernel]
    out = []
    for arg in kernel.adj.args[1:]:
        suffix = next((s for s in _SUFFIXES if arg.label.endswith(s)), None)
        if suffix is None:
            raise ValueError(f"kernel {kernel.key}: argument {arg.label!r} is not named <field>_in, _inout or _out")
        out.append((arg.label, arg.label[: -len(suffix)]))
    _NAMES[kernel] = tuple(out)
    return _NAMES[kernel]


def launch(kernel, dim: int | tuple[int, ...], m: RunConstants, *sources) -> None:
    """Launch ``kernel`` over ``dim`` threads with ``m`` and each buffer taken from the one source that has its field."""
    args = [m]
    for arg, field in _buffer_names(kernel):
        found = [s for s in sources if hasattr(s, field)]
        if len(found) != 1:
            raise ValueError(f"kernel {kernel.key}: {len(found)} of the given sources hold {field!r} (for {arg})")
        args.append(getattr(found[0], field))
    wp.launch(kernel, dim=dim, inputs=args, device=args[1].device)
