"""Evaluation metrics against plain numpy and hand-built cases."""

from __future__ import annotations

import numpy as np
import pytest

from csd import metrics


def test_episode_mean_speed_matches_loop_reference():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(6, 9, 3))
    mask = rng.random((6, 9)) > 0.3
    mask[:, 0] = True
    want = [np.mean([np.sqrt(np.sum(v[i, t] ** 2)) for t in range(9) if mask[i, t]]) for i in range(6)]
    np.testing.assert_allclose(metrics.episode_mean_speed(v, mask), want, rtol=1e-12)


def test_episode_mean_speed_refuses_empty_rows():
    with pytest.raises(ValueError, match="no valid sample"):
        metrics.episode_mean_speed(np.ones((2, 3, 3)), np.array([[True, True, True], [False, False, False]]))


def test_speed_histogram_bins_and_integrates_to_one():
    speeds = np.array([0.05, 0.1, 0.25, 1.1, 2.95, 3.0, -0.2])  # −0.2 → first bin, 3.0 → last (closed) bin
    h = metrics.speed_histogram(speeds, 0.0, 3.0, bins=6)
    assert h["counts"] == [4, 0, 1, 0, 0, 2]
    np.testing.assert_allclose(h["edges"], np.linspace(0, 3, 7))
    assert np.sum(np.array(h["density"]) * 0.5) == pytest.approx(1.0)


def test_speed_histograms_grow_by_whole_bins_to_the_fastest_speed_of_any_key():
    rng = np.random.default_rng(3)
    slow, fast = rng.uniform(0, 1, 50), np.append(rng.uniform(0, 4.2, 49), 4.2)
    hs = metrics.speed_histograms({"slow": slow, "fast": fast}, 0.0, 3.0, bins=6)
    for key, v in (("slow", slow), ("fast", fast)):
        np.testing.assert_allclose(hs[key]["edges"], np.linspace(0, 4.5, 10))  # 4.2 needs 3 more bins of 0.5
        counts, _ = np.histogram(v, bins=9, range=(0, 4.5))
        assert hs[key]["counts"] == counts.tolist()
        assert np.sum(np.array(hs[key]["density"]) * 0.5) == pytest.approx(1.0)
    assert len(metrics.speed_histogram(fast, 0.0, 3.0, 6)["counts"]) == 9
    assert len(metrics.speed_histogram(slow, 0.0, 3.0, 6)["counts"]) == 6


def test_speed_summary():
    s = metrics.speed_summary(np.array([0.1, 0.4, 0.6, 2.0]))
    assert s["mean"] == pytest.approx(0.775)
    assert s["std"] == pytest.approx(np.std([0.1, 0.4, 0.6, 2.0]))
    assert s["fraction_below"] == pytest.approx(0.5)


def test_occupied_cells_counts_distinct_squares_of_masked_samples():
    xy = np.array([[[0.1, 0.1], [0.9, 0.2], [1.1, 0.2], [-0.1, 0.5]],
                   [[5.5, 5.5], [0.5, 0.5], [-3.2, -0.1], [-3.9, -0.9]]])
    mask = np.array([[True, True, True, True], [False, True, True, True]])
    # cells (0,0), (1,0), (-1,0) from world 0; (0,0) again, (-4,-1) twice from world 1; (5,5) is masked out
    assert metrics.occupied_cells(xy, mask, 1.0) == 4
    assert metrics.occupied_cells(xy, mask, 10.0) == 3  # (0,0), (-1,0) from (-0.1, 0.5), (-1,-1)
    assert metrics.occupied_cells(xy, np.zeros_like(mask), 1.0) == 0


def test_first_and_last_index():
    mask = np.array([[False, True, True, False], [False, False, False, False], [True, False, False, True]])
    np.testing.assert_array_equal(metrics.first_index(mask), [1, -1, 0])
    np.testing.assert_array_equal(metrics.last_index(mask), [2, -1, 3])


def test_displacement_uses_first_and_last_valid_sample():
    xy = np.array([[[0, 0], [1, 0], [3, 4], [100, 100]]], dtype=float)
    assert metrics.displacement(xy, np.array([[True, True, True, False]]))[0] == pytest.approx(5.0)


def _scripted_motion():
    """x over time for a goal at x = 1: reach at sample 3, two exits, final error 0.05."""
    x = np.array([0.0, 0.4, 0.7, 0.9, 1.1, 1.3, 1.1, 1.0, 0.6, 0.9, 1.05])
    xy = np.stack((x, np.zeros_like(x)), axis=1)[None]
    return xy, np.ones((1, len(x)), dtype=bool)


def test_goal_metrics_on_scripted_overshooting_motion():
    xy, mask = _scripted_motion()
    speed = np.arange(11, dtype=float)[None]
    m = metrics.goal_segment_metrics(xy, speed, mask, np.array([[1.0, 0.0]]), dt=0.02, radius=0.25)
    # inside (|x − 1| < 0.25): samples 3, 4, 6, 7, 9, 10; exits at 4→5 and 7→8
    assert m["overshoots"][0] == 2
    assert m["time_to_reach"][0] == pytest.approx(3 * 0.02)
    assert m["final_error"][0] == pytest.approx(0.05)
    assert m["final_speed"][0] == 10.0
    assert np.isnan(m["heading_error"][0])


def test_goal_metrics_respect_the_segment_mask():
    xy, mask = _scripted_motion()
    mask[:, :2] = False  # segment starts at sample 2
    mask[:, 8:] = False  # and ends at sample 7 (e.g. a fall)
    m = metrics.goal_segment_metrics(xy, np.zeros((1, 11)), mask, np.array([[1.0, 0.0]]), dt=0.1)
    assert m["overshoots"][0] == 1
    assert m["time_to_reach"][0] == pytest.approx(0.1)  # reached at sample 3, one step after the start
    assert m["final_error"][0] == pytest.approx(0.0)
    assert m["final_index"][0] == 7


def test_goal_metrics_never_reached_and_empty_segment():
    xy = np.zeros((2, 5, 2))
    mask = np.array([[True] * 5, [False] * 5])
    m = metrics.goal_segment_metrics(xy, np.zeros((2, 5)), mask, np.array([[2.0, 0.0], [0.0, 0.0]]), dt=0.1)
    assert np.isnan(m["time_to_reach"][0]) and m["overshoots"][0] == 0
    assert m["final_error"][0] == pytest.approx(2.0)
    assert np.isnan(m["final_error"][1]) and m["final_index"][1] == -1


def test_heading_error_is_wrapped():
    xy = np.zeros((1, 3, 2))
    yaw = np.array([[0.0, 3.0, 3.1]])
    m = metrics.goal_segment_metrics(xy, np.zeros((1, 3)), np.ones((1, 3), bool), np.zeros((1, 2)), 0.1,
                                     yaw=yaw, goal_yaw=np.array([-3.1]))
    assert m["heading_error"][0] == pytest.approx(2 * np.pi - 6.2)


def test_a_turn_through_pi_is_found_on_the_sampled_path_of_the_shorter_turn():
    rng = np.random.default_rng(4)
    start, goal = rng.uniform(-3 * np.pi, 3 * np.pi, 400), rng.uniform(-3 * np.pi, 3 * np.pi, 400)
    a = np.angle(np.exp(1j * start))  # the start as a heading in (−π, π]
    path = a[:, None] + np.linspace(0.0, 1.0, 2001) * np.angle(np.exp(1j * (goal - start)))[:, None]
    want = np.any(np.abs(path) > np.pi, axis=1)
    assert 0.1 < want.mean() < 0.9
    np.testing.assert_array_equal(metrics.turns_through_pi(start, goal), want)


def _segment(final_error, heading_error, final_index):
    return {"final_error": np.array(final_error, float), "heading_error": np.array(heading_error, float),
            "time_to_reach": np.array([0.1, np.nan, 0.3]), "overshoots": np.array([0, 2, 1]),
            "final_index": np.array(final_index)}


def test_goal_success_needs_reach_no_fall_and_the_heading():
    m = _segment([0.1, 0.1, 0.3], [0.1, 0.5, 0.1], [5, 5, 5])
    np.testing.assert_array_equal(metrics.goal_success(m, np.array([False, False, False]), 0.25), [True, True, False])
    np.testing.assert_array_equal(metrics.goal_success(m, np.array([True, False, False]), 0.25, 0.26),
                                  [False, False, False])
    empty = _segment([np.nan] * 3, [np.nan] * 3, [-1, -1, -1])
    assert not metrics.goal_success(empty, np.zeros(3, bool), 0.25).any()


def test_goal_summary_over_every_world_and_goal():
    segments = [_segment([0.1, 0.2, np.nan], [0.1, np.nan, 0.3], [4, 4, -1]),
                _segment([0.5, 0.3, 0.4], [0.2, 0.2, 0.2], [9, 9, 9])]
    success = np.array([[True, False], [True, False], [False, False]])
    s = metrics.goal_summary(segments, success, np.array([False, False, True]), heading=True)
    assert s["success_rate"] == pytest.approx(2 / 6)
    assert s["final_error_mean"] == pytest.approx(np.mean([0.1, 0.2, 0.5, 0.3, 0.4]))
    assert s["reach_rate"] == pytest.approx(4 / 6) and s["time_to_reach_median"] == pytest.approx(0.2)
    assert s["overshoots_mean"] == pytest.approx(1.0) and s["fall_fraction"] == pytest.approx(1 / 3)
    assert s["heading_error_mean"] == pytest.approx(np.mean([0.1, 0.3, 0.2, 0.2, 0.2]))
    never = [_segment([np.nan] * 3, [np.nan] * 3, [-1] * 3) | {"time_to_reach": np.full(3, np.nan)}]
    s = metrics.goal_summary(never, np.zeros((3, 1), bool), np.zeros(3, bool))
    assert s["final_error_mean"] is None and s["time_to_reach_median"] is None and "heading_error_mean" not in s


def _time_to_fraction_reference(curve, fraction, window):
    measured = [i for i, v in enumerate(curve) if np.isfinite(v)]
    means = {measured[k + window - 1]: np.mean([curve[j] for j in measured[k:k + window]])
             for k in range(len(measured) - window + 1)}
    final = means[measured[-1]]
    if final <= 0:
        return None
    return {"index": min(i for i, m in means.items() if m >= fraction * final), "final": final}


@pytest.mark.parametrize("seed", range(5))
def test_time_to_fraction_matches_a_loop_on_noisy_rising_curves(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(30, 200))
    curve = 3.0 * (1 - np.exp(-np.arange(n) / rng.uniform(5, 50))) + rng.normal(0, 0.2, n)
    curve[rng.random(n) < 0.1] = np.nan  # iterations in which no episode ended
    window = max(1, int(np.isfinite(curve).sum()) // 20)
    got = metrics.time_to_fraction(curve, 0.9)
    want = _time_to_fraction_reference(curve, 0.9, window)
    assert got["index"] == want["index"] and got["final"] == pytest.approx(want["final"])
    assert np.isfinite(curve[got["index"]])


def test_time_to_fraction_is_not_fooled_by_one_early_spike_and_needs_a_positive_level():
    curve = np.r_[0.0, 0.0, 5.0, np.zeros(37), np.linspace(0, 2, 20), np.full(40, 2.0)]
    assert metrics.time_to_fraction(curve, 0.9, window=1)["index"] == 2  # unsmoothed, the spike counts
    reached = metrics.time_to_fraction(curve, 0.9, window=5)
    assert reached["final"] == pytest.approx(2.0) and reached["index"] == 60  # the ramp's trailing mean of 5
    assert metrics.time_to_fraction(np.zeros(10)) is None
    assert metrics.time_to_fraction(np.full(4, np.nan)) is None
