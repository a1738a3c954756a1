"""The goal controller's z_des against a numpy reference: s_des, the radius clip and the 3-D yaw case."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from csd.goal import GoalController, replace_yaw, yaw_of_quat
from kernels.observations import STATE_DIM, STATE_FIELDS, slices

S = slices(STATE_FIELDS)
POS, QUAT = (S["base_pos"].start, S["base_pos"].stop), (S["base_quat"].start, S["base_quat"].stop)


def _quat_zyx(yaw, pitch, roll):
    """(x, y, z, w) of Rz(yaw) Ry(pitch) Rx(roll), the numpy reference composition."""
    cy, sy, cp, sp, cr, sr = (f(a / 2) for a in (yaw, pitch, roll) for f in (np.cos, np.sin))
    return np.stack((sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
                     cr * cp * cy + sr * sp * sy), axis=-1)


def _canonical(q):
    return np.where(q[..., 3:4] < 0, -q, q)


def _encoder(state_dim: int, skill_dim: int, seed: int) -> nn.Module:
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(state_dim, 16), nn.Tanh(), nn.Linear(16, skill_dim)).double()


def _phi_numpy(enc: nn.Module, s: np.ndarray) -> np.ndarray:
    w1, b1, w2, b2 = (p.detach().numpy() for p in enc.parameters())
    return np.tanh(s @ w1.T + b1) @ w2.T + b2


def _states(rng, n):
    yaw, pitch, roll = rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n)
    s = rng.normal(size=(n, STATE_DIM))
    s[:, QUAT[0]:QUAT[1]] = _canonical(_quat_zyx(yaw, pitch, roll))
    return s, yaw, pitch, roll


def _clip(z, radius):
    n = np.linalg.norm(z, axis=1, keepdims=True)
    return z * np.minimum(1.0, radius / n)


@pytest.mark.parametrize("radius", [1e3, 0.05])
def test_z_des_2d_goal_matches_reference(radius):
    rng = np.random.default_rng(0)
    s, *_ = _states(rng, 32)
    goal = rng.uniform(-3, 3, size=(32, 2))
    enc = _encoder(STATE_DIM, 2, 0)
    got = GoalController(enc, POS, QUAT, radius)(torch.from_numpy(s), torch.from_numpy(goal)).detach().numpy()
    s_des = s.copy()
    s_des[:, POS[0]:POS[0] + 2] = goal  # x, y to the goal, height and everything else kept
    want = _clip(_phi_numpy(enc, s_des) - _phi_numpy(enc, s), radius)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)
    norms = np.linalg.norm(got, axis=1)
    assert np.all(norms <= radius * (1 + 1e-12))
    if radius < 1:
        assert np.sum(np.isclose(norms, radius, rtol=1e-10)) >= 16  # the clip is exercised


def test_unit_length_goal_skills_are_the_unit_latent_displacement():
    """METRA's native skills are unit vectors, so are its goal skills: (φ(s_des) − φ(s)) / ‖·‖ at any distance."""
    rng = np.random.default_rng(1)
    s, *_ = _states(rng, 32)
    goal = rng.uniform(-3, 3, size=(32, 2))
    enc = _encoder(STATE_DIM, 2, 1)
    got = GoalController(enc, POS, QUAT, 1.0, unit_length=True)(torch.from_numpy(s), torch.from_numpy(goal))
    s_des = s.copy()
    s_des[:, POS[0]:POS[0] + 2] = goal
    d = _phi_numpy(enc, s_des) - _phi_numpy(enc, s)
    np.testing.assert_allclose(got.detach().numpy(), d / np.linalg.norm(d, axis=1, keepdims=True), rtol=1e-10)
    assert np.linalg.norm(d, axis=1).min() < 0.5  # short displacements are lengthened, not only long ones cut


@pytest.mark.parametrize("unique_quat", [False, True])
def test_z_des_3d_goal_replaces_the_yaw_and_keeps_the_tilt(unique_quat):
    rng = np.random.default_rng(1)
    s, yaw, pitch, roll = _states(rng, 40)
    if not unique_quat:  # as integrated, a state's quaternion is on either cover
        s[:, QUAT[0]:QUAT[1]] *= rng.choice([-1.0, 1.0], size=(40, 1))
    goal = np.concatenate((rng.uniform(-3, 3, size=(40, 2)), rng.uniform(-np.pi, np.pi, size=(40, 1))), axis=1)
    enc = _encoder(STATE_DIM, 3, 1)
    radius = 0.3
    controller = GoalController(enc, POS, QUAT, radius, unique_quat=unique_quat)
    got = controller(torch.from_numpy(s), torch.from_numpy(goal)).detach().numpy()
    s_des = s.copy()
    s_des[:, POS[0]:POS[0] + 2] = goal[:, :2]
    q_des = _quat_zyx(goal[:, 2], pitch, roll)
    # Unique: the w ≥ 0 cover; else the one nearest the state's, where a turn of at most π would bring it.
    near = np.sign(np.sum(q_des * s[:, QUAT[0]:QUAT[1]], axis=1, keepdims=True))
    s_des[:, QUAT[0]:QUAT[1]] = _canonical(q_des) if unique_quat else near * q_des
    want = _clip(_phi_numpy(enc, s_des) - _phi_numpy(enc, s), radius)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-10)
    desired = controller.desired_state(torch.from_numpy(s), torch.from_numpy(goal)).detach().numpy()
    np.testing.assert_allclose(desired, s_des, atol=1e-12)
    assert np.all(desired[:, QUAT[1] - 1] >= 0) == unique_quat


def test_a_goal_heading_across_yaw_pi_is_a_short_turn_of_the_state():
    """A level base at yaw π − 0.01 and a goal yaw of −π + 0.01 are 0.02 rad apart: so are their quaternions,
    unless w ≥ 0 is kept, which puts the goal on the other side of a jump of 2."""
    s = np.zeros((1, STATE_DIM))
    s[:, QUAT[0]:QUAT[1]] = _quat_zyx(np.array([np.pi - 0.01]), np.zeros(1), np.zeros(1))
    goal = torch.tensor([[0.0, 0.0, -np.pi + 0.01]], dtype=torch.float64)
    enc = _encoder(STATE_DIM, 3, 2)
    for unique_quat, distance in ((False, 2 * np.sin(0.005)), (True, 2 * np.cos(0.005))):
        desired = GoalController(enc, POS, QUAT, 1.0, unique_quat=unique_quat).desired_state(torch.from_numpy(s), goal)
        step = desired[0, QUAT[0]:QUAT[1]].numpy() - s[0, QUAT[0]:QUAT[1]]
        assert np.linalg.norm(step) == pytest.approx(distance, rel=1e-9)


def test_yaw_of_quat_on_random_rotations():
    rng = np.random.default_rng(1)
    yaw, pitch, roll = rng.uniform(-np.pi, np.pi, 50), rng.uniform(-1.2, 1.2, 50), rng.uniform(-np.pi, np.pi, 50)
    q = torch.from_numpy(_quat_zyx(yaw, pitch, roll))
    np.testing.assert_allclose(np.angle(np.exp(1j * (yaw_of_quat(q).numpy() - yaw))), 0.0, atol=1e-9)
    np.testing.assert_allclose(yaw_of_quat(-q).numpy(), yaw_of_quat(q).numpy(), atol=1e-12)


def test_replace_yaw_sets_the_yaw():
    rng = np.random.default_rng(2)
    q = torch.from_numpy(_canonical(_quat_zyx(*(rng.uniform(-1, 1, (3, 20)) * [[3], [0.6], [0.6]]))))
    yaw = torch.from_numpy(rng.uniform(-np.pi, np.pi, 20))
    got = yaw_of_quat(replace_yaw(q, yaw))
    np.testing.assert_allclose(np.angle(np.exp(1j * (got - yaw).numpy())), 0.0, atol=1e-12)


def test_point_mass_state_with_a_heading_goal_is_refused():
    controller = GoalController(_encoder(2, 2, 0), (0, 2), None, 5.0)
    with pytest.raises(ValueError, match="base quaternion"):
        controller(torch.zeros(3, 2, dtype=torch.float64), torch.zeros(3, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match="position_columns"):
        GoalController(_encoder(2, 2, 0), (0, 1), None, 5.0)
