"""Masked reset: only masked worlds change, spawns are in range and deterministic."""

from types import SimpleNamespace

import numpy as np
import warp as wp

from kernels.constants import RunConstants
from kernels.reset import reset_worlds

W = 7
DEVICE = "cpu"
N_TERMS = 9
XY_RANGE, YAW_RANGE, NOISE, HEIGHT = 0.3, np.pi, 0.05, 0.6


class Buffers:
    def __init__(self, rng: np.random.Generator) -> None:
        a = lambda x: wp.array(x.astype(np.float32), device=DEVICE)  # noqa: E731
        self.reset_count = wp.zeros(W, dtype=wp.int32, device=DEVICE)
        self.joint_q = a(rng.normal(size=(W, 19)))
        self.joint_qd = a(rng.normal(size=(W, 18)))
        self.episode_length = wp.array(rng.integers(1, 300, W).astype(np.int32), device=DEVICE)
        self.actions = a(rng.normal(size=(W, 12)))
        self.prev_actions = a(rng.normal(size=(W, 12)))
        self.prev_joint_vel = a(rng.normal(size=(W, 12)))
        self.feet_air_time = a(rng.uniform(0, 1, size=(W, 4)))
        self.episode_sums = a(rng.normal(size=(W, N_TERMS)))
        self.spawn_xy = a(rng.normal(size=(W, 2)))

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: v.numpy().copy() for k, v in vars(self).items()}

    def reset(self, mask: np.ndarray, q_index: np.ndarray, q_nom: np.ndarray, seed: int) -> None:
        m = RunConstants()
        m.q_index, m.q_nom = (wp.array(x, device=DEVICE) for x in (q_index, q_nom))
        m.seed, m.spawn_height, m.spawn_xy_range, m.spawn_yaw_range, m.joint_noise = seed, HEIGHT, XY_RANGE, YAW_RANGE, NOISE
        reset_worlds(m, SimpleNamespace(reset_mask=wp.array(mask, dtype=wp.bool, device=DEVICE), **vars(self)))


def _setup(seed: int = 8):
    rng = np.random.default_rng(seed)
    q_index = (7 + rng.permutation(12)).astype(np.int32)
    q_nom = rng.uniform(-1, 1, 12).astype(np.float32)
    return rng, q_index, q_nom


def test_only_masked_worlds_change() -> None:
    rng, q_index, q_nom = _setup()
    mask = np.array([1, 0, 1, 0, 0, 1, 1], bool)
    # A diverged world resets like any other.
    buf = Buffers(rng)
    nan_q = buf.joint_q.numpy()
    nan_q[6, :] = np.nan
    buf.joint_q.assign(nan_q)
    before = buf.arrays()
    buf.reset(mask, q_index, q_nom, seed=0)
    after = buf.arrays()
    for name in before:
        np.testing.assert_array_equal(after[name][~mask], before[name][~mask], err_msg=name)
    np.testing.assert_array_equal(after["reset_count"], mask.astype(np.int32))

    q = after["joint_q"][mask]
    assert np.all(np.isfinite(q))
    np.testing.assert_array_equal(q[:, 2], np.float32(HEIGHT))
    np.testing.assert_array_equal(after["spawn_xy"][mask], q[:, 0:2])
    assert np.all(np.abs(q[:, 0:2]) <= XY_RANGE + 1e-5)
    np.testing.assert_allclose(np.linalg.norm(q[:, 3:7], axis=1), 1.0, rtol=1e-6)
    np.testing.assert_array_equal(q[:, 3:5], 0.0)
    assert np.all(q[:, 6] >= 0)
    dq = q[:, q_index] - q_nom
    assert np.all(np.abs(dq) <= NOISE + 1e-6) and np.any(np.abs(dq) > 0.1 * NOISE)
    zeroed = ("joint_qd", "episode_length", "actions", "prev_actions", "prev_joint_vel", "feet_air_time")
    zeroed += ("episode_sums",)
    for name in zeroed:
        np.testing.assert_array_equal(after[name][mask], 0, err_msg=name)


def test_deterministic_per_seed_and_counter() -> None:
    rng, q_index, q_nom = _setup()
    mask = np.ones(W, bool)
    a, b, c = Buffers(rng), Buffers(rng), Buffers(rng)
    a.reset(mask, q_index, q_nom, seed=1)
    b.reset(mask, q_index, q_nom, seed=1)
    c.reset(mask, q_index, q_nom, seed=2)
    first = a.joint_q.numpy().copy()  # on the CPU numpy() aliases the warp buffer
    np.testing.assert_array_equal(first, b.joint_q.numpy())
    assert not np.allclose(first, c.joint_q.numpy())
    # The next reset of a world draws a fresh sample; worlds differ from each other.
    a.reset(mask, q_index, q_nom, seed=1)
    assert not np.allclose(first[:, 0:2], a.joint_q.numpy()[:, 0:2])
    assert len(np.unique(first[:, 6])) == W
    # A world's stream depends only on its own resets, not on which other worlds reset.
    d = Buffers(rng)
    only_3 = np.zeros(W, bool)
    only_3[3] = True
    d.reset(only_3, q_index, q_nom, seed=1)
    np.testing.assert_array_equal(d.joint_q.numpy()[3], first[3])
