"""PD kernels against the formula in numpy."""

from types import SimpleNamespace

import numpy as np
import pytest
import warp as wp

from kernels.constants import RunConstants
from kernels.pd import action_to_target, pd_torques

W = 7
DEVICE = "cpu"


def _index_maps(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    # A shuffled map catches any kernel that assumes canonical == Newton order.
    return (7 + rng.permutation(12)).astype(np.int32), (6 + rng.permutation(12)).astype(np.int32)


def test_action_to_target_matches_numpy() -> None:
    rng = np.random.default_rng(0)
    actions = rng.normal(size=(W, 12)).astype(np.float32)
    q_nom = rng.uniform(-1, 1, size=12).astype(np.float32)
    m = RunConstants()
    m.q_nom, m.action_scale = wp.array(q_nom, device=DEVICE), 0.5
    d = SimpleNamespace(actions=wp.array(actions, device=DEVICE), q_target=wp.zeros((W, 12), dtype=wp.float32, device=DEVICE))
    action_to_target(m, d)
    np.testing.assert_allclose(d.q_target.numpy(), q_nom + 0.5 * actions, rtol=1e-6, atol=1e-6)


def _dc_reference(raw: np.ndarray, qd: np.ndarray, saturation: float, limit: float, vmax: float) -> np.ndarray:
    """Isaac Lab's DCMotor._clip_effort, written as there."""
    max_effort = np.clip(saturation * (1.0 - qd / vmax), 0.0, limit)
    min_effort = np.clip(saturation * (-1.0 - qd / vmax), -limit, 0.0)
    return np.clip(raw, min_effort, max_effort)


@pytest.mark.parametrize("actuator", ["dc", "ideal"])
def test_pd_torques_match_numpy_with_clipping(actuator: str) -> None:
    rng = np.random.default_rng(1)
    q_index, qd_index = _index_maps(rng)
    joint_q = rng.normal(size=(W, 19)).astype(np.float32)
    # Speeds well past the velocity limits, where the DC motor can only brake.
    joint_qd = rng.normal(scale=8.0, size=(W, 18)).astype(np.float32)
    q_target = rng.normal(size=(W, 12)).astype(np.float32)
    # Per-joint limits, as a robot whose knees are stronger than its hips (a Go2's) has.
    kp, kd = 80.0, 2.0
    saturation = rng.uniform(60.0, 140.0, 12).astype(np.float32)
    limit = (saturation * rng.uniform(0.5, 0.9, 12)).astype(np.float32)
    vmax = rng.uniform(5.0, 10.0, 12).astype(np.float32)
    joint_f = wp.array(np.full((W, 18), 123.0, np.float32), device=DEVICE)
    tau = wp.zeros((W, 12), dtype=wp.float32, device=DEVICE)
    m = RunConstants()
    m.q_index, m.qd_index = wp.array(q_index, device=DEVICE), wp.array(qd_index, device=DEVICE)
    a = lambda x: wp.array(x, device=DEVICE)  # noqa: E731
    m.kp, m.kd, m.saturation_effort, m.effort_limit = kp, kd, a(saturation), a(limit)
    m.motor_velocity_limit = a(vmax if actuator == "dc" else np.full(12, np.inf, np.float32))
    pd_torques(m, SimpleNamespace(joint_q=a(joint_q), joint_qd=a(joint_qd), q_target=a(q_target), joint_f=joint_f, tau=tau))
    qd = joint_qd[:, qd_index]
    raw = kp * (q_target - joint_q[:, q_index]) - kd * qd
    if actuator == "dc":
        expected_tau = _dc_reference(raw, qd, saturation, limit, vmax)
        brake = np.abs(qd) > vmax
        assert brake.sum() > 5, "inputs must reach speeds past the velocity limit"
        # Past the limit the drive only brakes: its torque never pushes along the motion.
        assert np.all(expected_tau[brake] * np.sign(qd[brake]) <= 0)
        curve = (np.abs(expected_tau) < limit) & (np.abs(expected_tau) > 0) & (expected_tau != raw)
        assert curve.sum() > 5, "inputs must land on the sloped part of the torque-speed curve"
    else:
        expected_tau = np.clip(raw, -limit, limit)
    assert np.any(np.abs(raw) > limit) and np.any(np.abs(raw) < limit), "inputs must exercise both regimes"
    np.testing.assert_allclose(tau.numpy(), expected_tau, rtol=1e-5, atol=1e-4)
    expected_f = np.zeros((W, 18), np.float32)
    expected_f[:, qd_index] = expected_tau
    np.testing.assert_allclose(joint_f.numpy(), expected_f, rtol=1e-5, atol=1e-4)
