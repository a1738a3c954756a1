"""Observation packing against plain numpy quaternion maths."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
import warp as wp

from kernels.constants import RunConstants
from kernels.data import Observations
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
    s = slices(CRITIC_FIELDS + (("skill", D),))
    assert s["base_height"] == slice(46, 47)
    assert s["feet_contact"] == slice(47, 51)
    assert s["skill"] == slice(51, 51 + D)
    assert slices(STATE_FIELDS)["joint_vel"] == slice(25, 37)
    with pytest.raises(ValueError, match="twice"):
        slices((("a", 1), ("a", 2)))


@pytest.mark.parametrize("unique_quat", [False, True])
def test_pack_observations_matches_numpy(unique_quat: bool) -> None:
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
    skill = rng.normal(size=(W, D)).astype(np.float32)

    a = lambda x: wp.array(x, device=DEVICE)  # noqa: E731
    m = RunConstants()
    m.q_index, m.qd_index, m.q_nom = a(q_index), a(qd_index), a(q_nom)
    m.base_com, m.contact_threshold, m.unique_quat = wp.vec3(*base_com), threshold, unique_quat
    d = SimpleNamespace(joint_q=a(joint_q), joint_qd=a(joint_qd), actions=a(actions), contact_force=a(contact),
                        projected_gravity=wp.zeros((W, 3), dtype=wp.float32, device=DEVICE))
    obs = Observations.zeros(W, D, DEVICE)
    obs.skill.assign(skill)
    pack_observations(m, d, obs)
    policy, critic, state, gravity = obs.policy, obs.critic, obs.state, d.projected_gravity

    R = _rotation_matrix(joint_q[:, 3:7].astype(np.float64))
    v_com, omega = joint_qd[:, 0:3].astype(np.float64), joint_qd[:, 3:6].astype(np.float64)
    # Independent route: velocity of the base origin in the world, then into the base frame.
    v_origin_world = v_com - np.cross(omega, np.einsum("nij,j->ni", R, base_com))
    v_b = np.einsum("nji,nj->ni", R, v_origin_world)
    omega_b = np.einsum("nji,nj->ni", R, omega)
    g_b = np.einsum("nji,j->ni", R, np.array([0.0, 0.0, -1.0]))
    # Unique: the w ≥ 0 cover; else the simulator's quaternion, whichever cover it is on.
    base_quat = np.where(quat[:, 3:4] < 0, -quat, quat) if unique_quat else quat
    joint_pos = joint_q[:, q_index] - q_nom
    joint_vel = joint_qd[:, qd_index]
    feet = (contact[:, 13:17] > threshold).astype(np.float32)

    tol = dict(rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(gravity.numpy(), g_b, **tol)

    expected = {
        "base_lin_vel": v_b,
        "base_ang_vel": omega_b,
        "base_quat": base_quat,
        "joint_pos": joint_pos,
        "joint_vel": joint_vel,
        "actions": actions,
        "base_height": joint_q[:, 2:3],
        "feet_contact": feet,
        "skill": skill,
        "base_pos": joint_q[:, 0:3],
    }
    for buf, fields in (
        (policy, POLICY_FIELDS + (("skill", D),)),
        (critic, CRITIC_FIELDS + (("skill", D),)),
        (state, STATE_FIELDS),
    ):
        out = buf.numpy()
        for name, sl in slices(fields).items():
            np.testing.assert_allclose(out[:, sl], expected[name], err_msg=name, **tol)

    pre_reset = SimpleNamespace(joint_q=d.joint_q, joint_qd=d.joint_qd,
                                next_state=wp.zeros((W, STATE_DIM), dtype=wp.float32, device=DEVICE),
                                projected_gravity=wp.zeros((W, 3), dtype=wp.float32, device=DEVICE))
    pack_state(m, pre_reset)
    np.testing.assert_array_equal(pre_reset.next_state.numpy(), state.numpy())
    np.testing.assert_array_equal(pre_reset.projected_gravity.numpy(), gravity.numpy())


def test_pack_observations_rejects_wrong_widths() -> None:
    z = lambda *s: wp.zeros(s, dtype=wp.float32, device=DEVICE)  # noqa: E731
    obs = dataclasses.replace(Observations.zeros(W, D, DEVICE), policy=z(W, POLICY_DIM))
    d = SimpleNamespace(joint_q=z(W, 19), joint_qd=z(W, 18), actions=z(W, 12), contact_force=z(W, 17),
                        projected_gravity=z(W, 3))
    with pytest.raises(ValueError, match="observation buffers"):
        pack_observations(RunConstants(), d, obs)


def test_a_buffer_is_taken_from_the_one_source_that_has_it() -> None:
    z = lambda *s: wp.zeros(s, dtype=wp.float32, device=DEVICE)  # noqa: E731
    obs = Observations.zeros(W, D, DEVICE)
    d = SimpleNamespace(joint_q=z(W, 19), joint_qd=z(W, 18), actions=z(W, 12), projected_gravity=z(W, 3))
    with pytest.raises(ValueError, match="0 of the given sources hold 'contact_force'"):
        pack_observations(RunConstants(), d, obs)
    d.contact_force, d.skill = z(W, 17), z(W, D)
    with pytest.raises(ValueError, match="2 of the given sources hold 'skill'"):
        pack_observations(RunConstants(), d, obs)
