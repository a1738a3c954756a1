"""The authoring tools' rotations against the quaternion product on random inputs."""

from __future__ import annotations

import numpy as np

from tools.rotations import matrix_to_quat, quat_xyzw_to_matrix


def _hamilton(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Product of quaternions (w, x, y, z)."""
    w1, v1, w2, v2 = a[0], a[1:], b[0], b[1:]
    return np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])


def test_the_matrix_rotates_as_the_quaternion_does_and_inverts_to_it():
    rng = np.random.default_rng(0)
    for q in rng.normal(size=(200, 4)):
        q /= np.linalg.norm(q)  # (w, x, y, z)
        v = rng.normal(size=3)
        rotated = _hamilton(_hamilton(q, np.concatenate([[0.0], v])), q * [1, -1, -1, -1])[1:]
        m = quat_xyzw_to_matrix([q[1], q[2], q[3], q[0]])
        np.testing.assert_allclose(m @ v, rotated, atol=1e-12)
        back = matrix_to_quat(m)
        assert back[0] >= 0
        np.testing.assert_allclose(back, q if q[0] >= 0 else -q, atol=1e-12)
