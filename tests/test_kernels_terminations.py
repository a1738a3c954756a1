"""Time-outs, base contact and non-finite worlds."""

from types import SimpleNamespace

import numpy as np
import torch
import warp as wp

from kernels.constants import RunConstants
from kernels.terminations import compute_terminations

W = 7
DEVICE = "cpu"
THRESHOLD = 1.0


class Buffers:
    def __init__(self, episode_length: np.ndarray) -> None:
        self.episode_length = wp.array(episode_length.astype(np.int32), device=DEVICE)
        self.nonfinite_count = wp.zeros(1, dtype=wp.int32, device=DEVICE)
        self.done = wp.zeros(W, dtype=wp.float32, device=DEVICE)
        self.time_out = wp.zeros(W, dtype=wp.float32, device=DEVICE)
        self.reset_mask = wp.zeros(W, dtype=wp.bool, device=DEVICE)

    def step(self, joint_q, joint_qd, contact, max_len: int, on_base_contact: bool) -> None:
        a = lambda x: wp.array(x, device=DEVICE)  # noqa: E731
        m = RunConstants()
        m.contact_threshold, m.max_episode_length, m.terminate_on_base_contact = THRESHOLD, max_len, on_base_contact
        given = SimpleNamespace(joint_q=a(joint_q), joint_qd=a(joint_qd), contact_force=a(contact))
        compute_terminations(m, SimpleNamespace(**vars(given), **vars(self)))


def _state(rng):
    return (
        rng.normal(size=(W, 19)).astype(np.float32),
        rng.normal(size=(W, 18)).astype(np.float32),
        np.zeros((W, 17), np.float32),
    )


def test_time_out_base_contact_and_nan() -> None:
    rng = np.random.default_rng(7)
    lengths = np.array([0, 8, 9, 9, 3, 5, 9])
    joint_q, joint_qd, contact = _state(rng)
    contact[3, 0] = 5.0  # times out and touches: terminated, not a time-out
    contact[4, 0] = 5.0
    contact[5, 0] = 0.5  # below the threshold
    contact[1, 13:17] = 100.0  # feet never terminate
    joint_qd[6, 17] = np.nan
    buf = Buffers(lengths)
    buf.step(joint_q, joint_qd, contact, 10, True)
    np.testing.assert_array_equal(buf.episode_length.numpy(), lengths + 1)
    np.testing.assert_array_equal(buf.time_out.numpy(), [0, 0, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(buf.done.numpy(), [0, 0, 1, 1, 1, 0, 1])
    np.testing.assert_array_equal(buf.reset_mask.numpy(), buf.done.numpy().astype(bool))
    assert buf.nonfinite_count.numpy()[0] == 1

    # Without base-contact terminations only the time-outs and the NaN world end; the counter accumulates.
    buf = Buffers(lengths)
    joint_q[0, 4] = np.inf
    buf.step(joint_q, joint_qd, contact, 10, False)
    np.testing.assert_array_equal(buf.time_out.numpy(), [0, 0, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(buf.done.numpy(), [1, 0, 1, 1, 0, 0, 1])
    assert buf.nonfinite_count.numpy()[0] == 2
    buf.step(joint_q, joint_qd, contact, 10, False)
    assert buf.nonfinite_count.numpy()[0] == 4


def test_reset_mask_is_a_torch_bool_view() -> None:
    buf = Buffers(np.zeros(W))
    t = wp.to_torch(buf.reset_mask)
    assert t.dtype == torch.bool and t.data_ptr() == buf.reset_mask.ptr
