"""The Newton scene built from the committed USD: layout, conventions, standing, contacts, resets, errors."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from csd.config import SceneConfig
from csd.env.scene import Scene, describe
from kernels.layout import CONTACT_GROUPS, FOOT_GROUPS
from robots import ANYMAL_C

KP, KD = 120.0, 3.0


@wp.kernel
def _pd_hold(
    joint_q_in: wp.array2d[wp.float32],
    joint_qd_in: wp.array2d[wp.float32],
    q_index_in: wp.array[wp.int32],
    qd_index_in: wp.array[wp.int32],
    target_in: wp.array[wp.float32],
    kp: float,
    kd: float,
    joint_f_out: wp.array2d[wp.float32],
):
    """joint_f_out[w, qd_index[j]] = kp (target[j] - q) - kd qd  [N·m], canonical joint j."""
    w, j = wp.tid()
    q = joint_q_in[w, q_index_in[j]]
    qd = joint_qd_in[w, qd_index_in[j]]
    joint_f_out[w, qd_index_in[j]] = kp * (target_in[j] - q) - kd * qd


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene(SceneConfig(), 2, "cpu")


def simulate(scene: Scene, steps: int) -> None:
    target = wp.array(ANYMAL_C.nominal_q, dtype=wp.float32, device=scene.device)
    for _ in range(steps):
        wp.launch(
            _pd_hold,
            dim=(scene.world_count, 12),
            inputs=[scene.joint_q_2d, scene.joint_qd_2d, scene.joint_q_index, scene.joint_qd_index, target, KP, KD],
            outputs=[scene.joint_f_2d],
            device=scene.device,
        )
        scene.step(scene.physics_dt)


def test_layout(scene):
    assert scene.physics_dt == pytest.approx(1.0 / 400.0)
    assert (scene.coords_per_world, scene.dofs_per_world, scene.bodies_per_world) == (19, 18, 13)
    assert scene.joint_q_2d.shape == (2, 19) and scene.joint_qd_2d.shape == (2, 18) and scene.joint_f_2d.shape == (2, 18)
    assert scene.joint_q_2d.ptr == scene.state.joint_q.ptr
    assert scene.joint_qd_2d.ptr == scene.state.joint_qd.ptr
    assert scene.joint_f_2d.ptr == scene.control.joint_f.ptr
    # Each canonical joint's column holds its nominal angle (written into the model defaults by name).
    q = scene.joint_q_2d.numpy()
    idx, dof = scene.joint_q_index.numpy(), scene.joint_qd_index.numpy()
    np.testing.assert_allclose(q[:, idx], np.tile(ANYMAL_C.nominal_q, (2, 1)), atol=1e-7)
    np.testing.assert_array_equal(idx - 1, dof)
    labels = [scene.model.body_label[i].rsplit("/", 1)[-1] for i in range(scene.bodies_per_world)]
    assert labels[scene.base_body] == "base"
    assert [labels[i] for i in scene.shank_bodies] == ["LF_SHANK", "RF_SHANK", "LH_SHANK", "RH_SHANK"]
    assert [labels[i] for i in scene.hip_bodies] == ["LF_HIP", "RF_HIP", "LH_HIP", "RH_HIP"]
    assert (scene.max_contacts_per_world, scene.max_constraints_per_world) == (64, 256)  # SceneConfig's defaults
    text = describe(scene)
    assert "52.13485 kg" in text and "LF_HAA:7" in text


def test_free_joint_velocity_convention():
    """joint_qd[:3] is the base COM velocity in world frame, joint_qd[3:6] the angular velocity in world frame."""
    s = Scene(SceneConfig(), 1, "cpu")
    q = s.joint_q_2d.numpy()
    qd = np.zeros((1, 18), np.float32)
    q[0, :3] = (0.0, 0.0, 2.0)
    q[0, 3:7] = (0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4))  # yawed 90 deg: body x = world y
    qd[0, :3] = (1.0, 0.0, 0.0)
    qd[0, 3:6] = (0.0, 0.0, 10.0)
    s.joint_q_2d.assign(q)
    s.joint_qd_2d.assign(qd)
    s.reset_worlds(wp.array([True], dtype=wp.bool, device="cpu"))
    dt = 1e-3
    before = s.state.body_q.numpy()[0].copy()
    s.step(dt)
    after = s.state.body_q.numpy()[0]
    com = s.model.body_com.numpy()[0]

    def rot(x, y, z, w):
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )

    r0, r1 = rot(*before[3:7]), rot(*after[3:7])
    com_delta = (after[:3] + r1 @ com) - (before[:3] + r0 @ com)
    np.testing.assert_allclose(com_delta[:2], (1e-3, 0.0), atol=2e-6)  # the COM, not the origin, moves at v
    assert np.linalg.norm((after[:3] - before[:3])[:2] - (1e-3, 0.0)) > 1e-4
    dr = r1 @ r0.T
    spin = np.array([dr[2, 1] - dr[1, 2], dr[0, 2] - dr[2, 0], dr[1, 0] - dr[0, 1]]) / 2
    np.testing.assert_allclose(spin, (0.0, 0.0, 10.0 * dt), atol=2e-5)  # about world z, not body z


def test_stands_contacts_and_independent_worlds(scene):
    start_q = scene.joint_q_2d.numpy().copy()
    simulate(scene, 100)
    world0_at_100 = scene.joint_q_2d.numpy()[0].copy()
    simulate(scene, 300)
    q = scene.joint_q_2d.numpy()
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(scene.joint_qd_2d.numpy()))
    assert np.all((q[:, 2] > 0.48) & (q[:, 2] < 0.58)), q[:, 2]
    assert not scene.overflow_bits.numpy().any()
    scene.update_contacts()
    f = scene.contact_force.numpy()
    assert f.shape == (2, CONTACT_GROUPS)
    assert np.all(f[:, list(FOOT_GROUPS)] > 20.0), f  # every foot carries weight
    assert np.all(f[:, 0] == 0.0), f  # the base does not touch
    weight = sum(b.mass for b in ANYMAL_C.bodies) * 9.81
    np.testing.assert_allclose(f.sum(axis=1), weight, rtol=0.1)

    # Reset both worlds to the start, then kick world 1: world 0 must replay its own trajectory.
    start_q[1, 2] += 0.05
    scene.joint_q_2d.assign(start_q)
    scene.joint_qd_2d.zero_()
    qd = scene.joint_qd_2d.numpy()
    qd[1, 3] = 2.0
    scene.joint_qd_2d.assign(qd)
    scene.reset_worlds(wp.array([True, True], dtype=wp.bool, device="cpu"))
    simulate(scene, 100)
    q = scene.joint_q_2d.numpy()
    np.testing.assert_allclose(q[0], world0_at_100, atol=1e-5)
    assert np.abs(q[1] - world0_at_100).max() > 1e-3


def test_bad_inputs(tmp_path):
    with pytest.raises(ValueError, match="world_count"):
        Scene(SceneConfig(), 0, "cpu")
    with pytest.raises(ValueError, match="unknown robot 'nope'"):
        Scene(SceneConfig(robot="nope"), 1, "cpu")
    missing = tmp_path / "missing.usda"
    with pytest.raises(FileNotFoundError, match="missing.usda"):
        Scene(SceneConfig(usd=str(missing)), 1, "cpu")
    broken = tmp_path / "broken.usda"
    broken.write_text("#usda 1.0\ndef Xform \"World\" {\n")
    with pytest.raises(ValueError, match="broken.usda"):
        Scene(SceneConfig(usd=str(broken)), 1, "cpu")
    empty = tmp_path / "empty.usda"
    empty.write_text("#usda 1.0\n")
    with pytest.raises(ValueError, match="empty.usda"):
        Scene(SceneConfig(usd=str(empty)), 1, "cpu")


def test_reset_mask_validation(scene):
    with pytest.raises(ValueError, match="world_mask"):
        scene.reset_worlds(wp.zeros(3, dtype=wp.bool, device="cpu"))
    with pytest.raises(ValueError, match="world_mask"):
        scene.reset_worlds(wp.zeros(2, dtype=wp.int32, device="cpu"))
