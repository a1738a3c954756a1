"""Every reward term against a numpy reference, and the air-time bookkeeping over several steps."""

from types import SimpleNamespace

import numpy as np
import pytest
import warp as wp

from kernels.constants import RunConstants
from kernels.rewards import NUM_TERMS, TERMS, compute_rewards, weight_vector

W = 7
DEVICE = "cpu"
DT = 0.02
THRESHOLD = 1.0
HEIGHT_TARGET = 0.6
VEL_LIMIT = 7.5
AIR_TARGET = 0.5
MAGNITUDES = (30.0, 10.0, 10.0, 2.5e-7, 5e-2, 1e-3, 2.0, 10.0, 5.0)


class Buffers:
    """Preallocated warp buffers of one reward call and its persistent state."""

    def __init__(self, weights: list[float], vel_excess_max: float = np.inf) -> None:
        self.vel_excess_max = vel_excess_max
        z = lambda *s: wp.zeros(s, dtype=wp.float32, device=DEVICE)  # noqa: E731
        self.weights = wp.array(np.array(weights, np.float32), device=DEVICE)
        self.feet_air_time = z(W, 4)
        self.prev_actions = z(W, 12)
        self.prev_joint_vel = z(W, 12)
        self.episode_sums = z(W, NUM_TERMS)
        self.terms = z(W, NUM_TERMS)
        self.reward = z(W)

    def step(self, s: dict[str, np.ndarray], q_index: np.ndarray, qd_index: np.ndarray, q_nom: np.ndarray) -> None:
        a = lambda x: wp.array(x, device=DEVICE)  # noqa: E731
        m = RunConstants()
        m.q_index, m.qd_index, m.q_nom, m.weights = a(q_index), a(qd_index), a(q_nom), self.weights
        m.contact_threshold, m.dt, m.base_height_target = THRESHOLD, DT, HEIGHT_TARGET
        m.joint_vel_limit, m.joint_vel_excess_max, m.air_time_target = VEL_LIMIT, self.vel_excess_max, AIR_TARGET
        buffers = {k: v for k, v in vars(self).items() if k not in ("weights", "vel_excess_max")}
        d = SimpleNamespace(
            joint_q=a(s["joint_q"]), joint_qd=a(s["joint_qd"]), actions=a(s["actions"]), tau=a(s["tau"]),
            projected_gravity=a(s["gravity"]), contact_force=a(s["contact"]), **buffers,
        )
        compute_rewards(m, d)


def _random_state(rng: np.random.Generator) -> dict[str, np.ndarray]:
    g = rng.normal(size=(W, 3))
    return {
        "joint_q": rng.normal(size=(W, 19)).astype(np.float32),
        "joint_qd": rng.normal(scale=6.0, size=(W, 18)).astype(np.float32),
        "actions": rng.normal(size=(W, 12)).astype(np.float32),
        "tau": rng.normal(scale=20.0, size=(W, 12)).astype(np.float32),
        "gravity": (g / np.linalg.norm(g, axis=1, keepdims=True)).astype(np.float32),
        "contact": np.where(rng.random((W, 17)) < 0.5, 0.0, rng.uniform(0.5, 50.0, (W, 17))).astype(np.float32),
    }


def _raw_reference(s, q_index, qd_index, q_nom, prev_actions, prev_joint_vel, air_time, vel_excess_max=np.inf):
    """Signed, unweighted terms and the next air time, as in the module docstring."""
    qd = s["joint_qd"][:, qd_index].astype(np.float64)
    contact = s["contact"] > THRESHOLD
    feet = contact[:, 13:17]
    t = air_time + DT
    touchdown = feet & (air_time > 0)
    raw = {
        "collisions": -contact[:, :13].sum(1).astype(np.float64),
        "feet_air_time": ((t - AIR_TARGET) * touchdown).sum(1),
        "joint_vel_limits": -np.minimum(np.maximum(np.abs(qd) - VEL_LIMIT, 0), vel_excess_max).sum(1),
        "joint_acc": -(((qd - prev_joint_vel) / DT) ** 2).sum(1),
        "action_rate": -((s["actions"] - prev_actions) ** 2).sum(1),
        "energy": -np.abs(qd * s["tau"]).sum(1),
        "nominal_joint_pos": -((s["joint_q"][:, q_index] - q_nom) ** 2).sum(1),
        "orientation": -(s["gravity"][:, 0] ** 2 + s["gravity"][:, 1] ** 2),
        "base_height": -((s["joint_q"][:, 2] - HEIGHT_TARGET) ** 2),
    }
    return np.stack([raw[n] for n in TERMS], 1), np.where(feet, 0.0, t)


def _maps(rng):
    return (
        (7 + rng.permutation(12)).astype(np.int32),
        (6 + rng.permutation(12)).astype(np.int32),
        rng.uniform(-1, 1, 12).astype(np.float32),
    )


@pytest.mark.parametrize("vel_excess_max", [np.inf, 1.0])
def test_every_term_and_bookkeeping_over_several_steps(vel_excess_max: float) -> None:
    rng = np.random.default_rng(3)
    q_index, qd_index, q_nom = _maps(rng)
    weights = np.array(weight_vector(TERMS, MAGNITUDES, DT))
    buf = Buffers(list(weights), vel_excess_max)
    capped = 0
    prev_actions = np.zeros((W, 12))
    prev_joint_vel = np.zeros((W, 12))
    air = np.zeros((W, 4))
    sums = np.zeros((W, NUM_TERMS))
    touchdowns = 0
    for _ in range(6):
        s = _random_state(rng)
        raw, air_next = _raw_reference(s, q_index, qd_index, q_nom, prev_actions, prev_joint_vel, air, vel_excess_max)
        capped += int((np.abs(s["joint_qd"][:, qd_index]) - VEL_LIMIT > vel_excess_max).sum())
        touchdowns += int(((s["contact"][:, 13:17] > THRESHOLD) & (air > 0)).sum())
        buf.step(s, q_index, qd_index, q_nom)
        terms = raw * weights
        sums += terms
        np.testing.assert_allclose(buf.terms.numpy(), terms, rtol=1e-4, atol=1e-7)
        np.testing.assert_allclose(buf.reward.numpy(), terms.sum(1), rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(buf.episode_sums.numpy(), sums, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(buf.feet_air_time.numpy(), air_next, rtol=1e-6, atol=1e-7)
        np.testing.assert_array_equal(buf.prev_actions.numpy(), s["actions"])
        np.testing.assert_array_equal(buf.prev_joint_vel.numpy(), s["joint_qd"][:, qd_index])
        prev_actions, prev_joint_vel, air = s["actions"], s["joint_qd"][:, qd_index], air_next
    assert touchdowns > 0, "the random contacts must produce touchdowns"
    assert capped > 0 or vel_excess_max == np.inf, "the random speeds must exceed the cap"


def test_air_time_scripted_gait() -> None:
    """One foot: 3 steps down, 30 steps up, down again → a single reward of 31·dt − target."""
    rng = np.random.default_rng(4)
    q_index, qd_index, q_nom = _maps(rng)
    weights = np.zeros(NUM_TERMS)
    weights[TERMS.index("feet_air_time")] = 1.0
    buf = Buffers(list(weights))
    rewards = []
    for down in [True] * 3 + [False] * 30 + [True] * 2:
        s = _random_state(rng)
        s["contact"][:] = 0.0
        s["contact"][:, 13] = 10.0 if down else 0.0
        buf.step(s, q_index, qd_index, q_nom)
        rewards.append(buf.terms.numpy()[0, TERMS.index("feet_air_time")])
    expected = np.zeros(len(rewards))
    expected[33] = 31 * DT - AIR_TARGET
    np.testing.assert_allclose(rewards, expected, atol=1e-5)
    assert expected[33] > 0 and buf.episode_sums.numpy()[0, TERMS.index("feet_air_time")] > 0


def test_undesirable_behaviour_lowers_every_term() -> None:
    rng = np.random.default_rng(5)
    q_index, qd_index, q_nom = _maps(rng)
    weights = np.array(weight_vector(TERMS, MAGNITUDES, DT))
    buf = Buffers(list(weights))
    buf.step(_random_state(rng), q_index, qd_index, q_nom)
    t = buf.terms.numpy()
    for name in TERMS:
        if name != "feet_air_time":  # the one reward: air time beyond its target scores above 0
            # Never above 0, and below it in some world of random (so, somewhere undesirable) states: a term
            # stuck at 0 fails.
            assert np.all(t[:, TERMS.index(name)] <= 0) and np.any(t[:, TERMS.index(name)] < 0), name


def test_inactive_and_non_finite_terms_score_zero() -> None:
    rng = np.random.default_rng(6)
    q_index, qd_index, q_nom = _maps(rng)
    weights = np.array(weight_vector(("energy", "base_height"), (1e-3, 5.0), DT))
    buf = Buffers(list(weights))
    s = _random_state(rng)
    s["joint_qd"][2, qd_index[0]] = np.nan
    buf.step(s, q_index, qd_index, q_nom)
    t = buf.terms.numpy()
    active = [TERMS.index("energy"), TERMS.index("base_height")]
    inactive = [k for k in range(NUM_TERMS) if k not in active]
    assert np.all(t[:, inactive] == 0.0)
    assert t[2, TERMS.index("energy")] == 0.0 and np.all(t[np.arange(W) != 2, TERMS.index("energy")] < 0)
    assert np.all(np.isfinite(buf.reward.numpy())) and np.all(np.isfinite(buf.episode_sums.numpy()))


def test_weight_vector() -> None:
    w = weight_vector(("energy", "collisions"), (2.0, 3.0), 0.5)
    assert w[TERMS.index("energy")] == 1.0 and w[TERMS.index("collisions")] == 1.5 and sum(w) == 2.5
    with pytest.raises(ValueError, match="unknown reward term 'jump'"):
        weight_vector(("jump",), (1.0,), DT)
    with pytest.raises(ValueError, match="magnitude"):
        weight_vector(("energy",), (-1.0,), DT)
    with pytest.raises(ValueError, match="length"):
        weight_vector(("energy",), (1.0, 2.0), DT)
