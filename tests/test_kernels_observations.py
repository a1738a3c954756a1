"""Observation packing against plain numpy quaternion maths."""

import numpy as np
import pytest
import warp as wp

from kernels.observations import (
    CRITIC_DIM,
    CRITIC_FIELDS,
    POLICY_DIM,
    POLICY_FIELDS,
    STATE_DIM,
    STATE_FIELDS,
    pack_observations,
    pack_state,
    slices,
    with_skill,
)

W = 7
D = 3
DEVICE = "cpu"


def _rotation_matrix(q: np.ndarray) -> np.ndarray:
    """Base → world rotation of unit quaternions (x, y, z, w), shape (n, 4) → (n, 3, 3)."""
    x, y, z, w = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def test_layout_sizes_and_slices() -> None:
    assert (POLICY_DIM, CRITIC_DIM, STATE_DIM) == (46, 51, 37)
    s = slices(with_skill(CRITIC_FIELDS, D))
    assert s["base_height"] == slice(46, 47)
    assert s["feet_contact"] == slice(47, 51)
    assert s["skill"] == slice(51, 51 + D)
    assert slices(STATE_FIELDS)["joint_vel"] == slice(25, 37)
    with pytest.raises(ValueError, match="twice"):
        slices((("a", 1), ("a", 2)))
    with pytest.raises(ValueError, match="skill_dim"):
        with_skill(POLICY_FIELDS, 0)


def test_pack_observations_matches_numpy() -> None:
    rng = np.random.default_rng(2)
    q_index = (7 + rng.permutation(12)).astype(np.int32)
    qd_index = (6 + rng.permutation(12)).astype(np.int32)
    q_nom = rng.uniform(-1, 1, 12).astype(np.float32)
    quat = rng.normal(size=(W, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    quat[0, 3] = -abs(quat[0, 3])  # at least one world on the w < 0 cover
    quat[1, 3] = abs(quat[1, 3])
    joint_q = rng.normal(size=(W, 19)).astype(np.float32)
    joint_q[:, 3:7] = quat
    joint_qd = rng.normal(size=(W, 18)).astype(np.float32)
    base_com = np.array([0.05, -0.02, 0.03], np.float32)
    actions = rng.normal(size=(W, 12)).astype(np.float32)
    threshold = 1.0
    contact = rng.uniform(0.0, 2.0, size=(W, 17)).astype(np.float32)
    origin = rng.normal(size=(W, 2)).astype(np.float32)
    skill = rng.normal(size=(W, D)).astype(np.float32)

    policy = wp.zeros((W, POLICY_DIM + D), dtype=wp.float32, device=DEVICE)
    critic = wp.zeros((W, CRITIC_DIM + D), dtype=wp.float32, device=DEVICE)
    state = wp.zeros((W, STATE_DIM), dtype=wp.float32, device=DEVICE)
    gravity, lin, ang = (wp.zeros((W, 3), dtype=wp.float32, device=DEVICE) for _ in range(3))
    a = lambda x: wp.array(x, device=DEVICE)  # noqa: E731
    pack_observations(
        a(joint_q), a(joint_qd), a(q_index), a(qd_index), a(q_nom), wp.vec3(*base_com), a(actions),
        a(contact), threshold, a(origin), a(skill), policy, critic, state, gravity, lin, ang,
    )  # fmt: skip

    R = _rotation_matrix(joint_q[:, 3:7].astype(np.float64))
    v_com, omega = joint_qd[:, 0:3].astype(np.float64), joint_qd[:, 3:6].astype(np.float64)
    # Independent route: velocity of the base origin in the world, then into the base frame.
    v_origin_world = v_com - np.cross(omega, np.einsum("nij,j->ni", R, base_com))
    v_b = np.einsum("nji,nj->ni", R, v_origin_world)
    omega_b = np.einsum("nji,nj->ni", R, omega)
    g_b = np.einsum("nji,j->ni", R, np.array([0.0, 0.0, -1.0]))
    quat_canon = np.where(quat[:, 3:4] < 0, -quat, quat)
    assert np.all(quat_canon[:, 3] >= 0)
    joint_pos = joint_q[:, q_index] - q_nom
    joint_vel = joint_qd[:, qd_index]
    feet = (contact[:, 13:17] > threshold).astype(np.float32)

    tol = dict(rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(gravity.numpy(), g_b, **tol)
    np.testing.assert_allclose(lin.numpy(), v_b, **tol)
    np.testing.assert_allclose(ang.numpy(), omega_b, **tol)

    expected = {
        "base_lin_vel": v_b,
        "base_ang_vel": omega_b,
        "base_quat": quat_canon,
        "joint_pos": joint_pos,
        "joint_vel": joint_vel,
        "actions": actions,
        "base_height": joint_q[:, 2:3],
        "feet_contact": feet,
        "skill": skill,
        "base_pos": np.concatenate([joint_q[:, 0:2] - origin, joint_q[:, 2:3]], axis=1),
    }
    for buf, fields in (
        (policy, with_skill(POLICY_FIELDS, D)),
        (critic, with_skill(CRITIC_FIELDS, D)),
        (state, STATE_FIELDS),
    ):
        out = buf.numpy()
        for name, sl in slices(fields).items():
            np.testing.assert_allclose(out[:, sl], expected[name], err_msg=name, **tol)

    state_only = wp.zeros((W, STATE_DIM), dtype=wp.float32, device=DEVICE)
    gravity_only = wp.zeros((W, 3), dtype=wp.float32, device=DEVICE)
    pack_state(
        a(joint_q), a(joint_qd), a(q_index), a(qd_index), a(q_nom), wp.vec3(*base_com), a(origin),
        state_only, gravity_only,
    )  # fmt: skip
    np.testing.assert_array_equal(state_only.numpy(), state.numpy())
    np.testing.assert_array_equal(gravity_only.numpy(), gravity.numpy())


def test_pack_observations_rejects_wrong_widths() -> None:
    z = lambda *s: wp.zeros(s, dtype=wp.float32, device=DEVICE)  # noqa: E731
    i = wp.zeros(12, dtype=wp.int32, device=DEVICE)
    with pytest.raises(ValueError, match="observation buffers"):
        pack_observations(
            z(W, 19), z(W, 18), i, i, z(12), wp.vec3(), z(W, 12), z(W, 17), 1.0, z(W, 2), z(W, D),
            z(W, POLICY_DIM), z(W, CRITIC_DIM + D), z(W, STATE_DIM), z(W, 3), z(W, 3), z(W, 3),
        )  # fmt: skip
