"""Evaluation metrics as pure functions of numpy arrays (no env, no torch).

Array conventions: trajectories are ``(N, T)`` samples of N worlds over T time samples, with a boolean
``mask`` of the same leading shape that says which samples count (the episode had not ended, the
sample belongs to the goal segment being scored, ...). Positions are metres, velocities m/s, angles
rad, times s. A masked-out sample never enters a metric.
"""

from __future__ import annotations

import math

import numpy as np

REACH_RADIUS = 0.25
"""[m] a goal counts as reached inside this distance (the paper's hardware tolerance)."""

HEADING_TOLERANCE = 0.26
"""[rad] a goal heading counts as reached inside this error (about 15°)."""

SLOW_SPEED = 0.5
"""[m/s] episodes whose mean base speed is below this count as slow skills in the speed summary."""

SKILL_FRACTION = 0.9
"""Time to skills: when a training curve first reaches this fraction of its final level."""


def episode_mean_speed(velocity: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Mean over the masked samples of the speed ‖v‖ of each world.

    Args:
        velocity: (N, T, k) float [m/s].
        mask: (N, T) bool; every row needs at least one True sample.

    Returns:
        (N,) float [m/s].
    """
    velocity, mask = np.asarray(velocity, dtype=np.float64), np.asarray(mask, dtype=bool)
    if velocity.shape[:2] != mask.shape:
        raise ValueError(f"velocity {velocity.shape} and mask {mask.shape} disagree on (N, T)")
    count = mask.sum(axis=1)
    if np.any(count == 0):
        raise ValueError(f"{int(np.sum(count == 0))} world(s) have no valid sample to average")
    speed = np.linalg.norm(velocity, axis=-1)
    return (speed * mask).sum(axis=1) / count


def speed_histograms(speeds: dict[str, np.ndarray], low: float = 0.0, high: float = 3.0,
                     bins: int = 15) -> dict[str, dict[str, list[float]]]:
    """One histogram per key over shared equal bins: [low, high] (the paper's Fig. 2: 0–3 m/s), grown by whole
    bins past ``high`` until the fastest speed of any key fits, so that a fast policy's speeds are not piled into
    the last bin; speeds below ``low`` fall in the first.

    Returns ``{key: {"edges": (n + 1,), "counts": (n,), "density": (n,)}}`` as lists, n ≥ ``bins``, where density
    is the fraction of the key's speeds per bin divided by the bin width [s/m] (it integrates to 1).
    """
    if bins <= 0 or not high > low:
        raise ValueError(f"speed histogram needs bins > 0 and high > low, got bins={bins}, [{low}, {high}]")
    speeds = {k: np.asarray(v, dtype=np.float64) for k, v in speeds.items()}
    width = (high - low) / bins
    fastest = max((float(v.max(initial=high)) for v in speeds.values()), default=high)
    bins += max(0, math.ceil((fastest - high) / width - 1e-9))
    out = {}
    for key, v in speeds.items():
        counts, edges = np.histogram(np.maximum(v, low), bins=bins, range=(low, low + bins * width))
        out[key] = {"edges": edges.tolist(), "counts": counts.tolist(),
                    "density": (counts / max(len(v), 1) / width).tolist()}
    return out


def speed_histogram(speeds: np.ndarray, low: float = 0.0, high: float = 3.0, bins: int = 15) -> dict[str, list[float]]:
    """:func:`speed_histograms` of one set of speeds."""
    return speed_histograms({"": speeds}, low, high, bins)[""]


def speed_summary(speeds: np.ndarray, slow: float = SLOW_SPEED) -> dict[str, float]:
    """Mean, standard deviation and the fraction of speeds below ``slow``."""
    speeds = np.asarray(speeds, dtype=np.float64)
    return {"mean": float(speeds.mean()), "std": float(speeds.std()), "fraction_below": float(np.mean(speeds < slow)),
            "slow_threshold": float(slow)}


def occupied_cells(xy: np.ndarray, mask: np.ndarray, cell: float = 1.0) -> int:
    """Number of distinct ``cell`` × ``cell`` squares of the XY plane visited by any masked sample (METRA's coverage).

    Args:
        xy: (N, T, 2) float [m].
        mask: (N, T) bool.
        cell: square side [m].
    """
    if cell <= 0:
        raise ValueError(f"cell size must be > 0, got {cell}")
    xy, mask = np.asarray(xy, dtype=np.float64), np.asarray(mask, dtype=bool)
    points = xy[mask]
    if points.size == 0:
        return 0
    return int(len(np.unique(np.floor(points / cell).astype(np.int64), axis=0)))


def first_index(mask: np.ndarray) -> np.ndarray:
    """(N,) int: the first True column of each row of a (N, T) mask, −1 where none."""
    mask = np.asarray(mask, dtype=bool)
    return np.where(mask.any(axis=1), mask.argmax(axis=1), -1)


def last_index(mask: np.ndarray) -> np.ndarray:
    """(N,) int: the last True column of each row of a (N, T) mask, −1 where none."""
    mask = np.asarray(mask, dtype=bool)
    T = mask.shape[1]
    return np.where(mask.any(axis=1), T - 1 - mask[:, ::-1].argmax(axis=1), -1)


def displacement(xy: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(N,) [m] distance between the first and the last masked sample of each world (the travelled distance
    the env logs: end of episode vs spawn); 0 for a world without samples."""
    xy = np.asarray(xy, dtype=np.float64)
    first, last = first_index(mask), last_index(mask)
    rows = np.arange(xy.shape[0])
    d = np.linalg.norm(xy[rows, last] - xy[rows, first], axis=-1)
    return np.where(first >= 0, d, 0.0)


def first_reach(distance: np.ndarray, mask: np.ndarray, radius: float = REACH_RADIUS) -> np.ndarray:
    """(N,) int: the first masked sample with ``distance < radius``, −1 where it never happens."""
    return first_index(np.asarray(mask, dtype=bool) & (np.asarray(distance) < radius))


def count_exits(distance: np.ndarray, mask: np.ndarray, radius: float = REACH_RADIUS) -> np.ndarray:
    """(N,) int overshoots: how often a world leaves the ``radius`` ball between two consecutive masked samples.

    A world outside the ball has never been inside before its first reach, so every exit counted is an
    exit after having reached the goal.
    """
    mask = np.asarray(mask, dtype=bool)
    inside = np.asarray(distance) < radius
    both = mask[:, 1:] & mask[:, :-1]
    return (both & inside[:, :-1] & ~inside[:, 1:]).sum(axis=1)


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to [−π, π)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def turns_through_pi(start_yaw: np.ndarray, goal_yaw: np.ndarray) -> np.ndarray:
    """Whether the shorter turn from ``start_yaw`` to ``goal_yaw`` [rad] passes through yaw ±π (bool, broadcast)."""
    start = wrap_angle(start_yaw)
    return np.abs(start + wrap_angle(np.asarray(goal_yaw) - start)) > np.pi


def goal_segment_metrics(
    xy: np.ndarray,
    speed: np.ndarray,
    mask: np.ndarray,
    goal_xy: np.ndarray,
    dt: float,
    yaw: np.ndarray | None = None,
    goal_yaw: np.ndarray | None = None,
    radius: float = REACH_RADIUS,
) -> dict[str, np.ndarray]:
    """Tracking metrics of one goal per world over the masked samples (the goal's segment).

    Args:
        xy: (N, T, 2) [m] base position samples, ``dt`` apart.
        speed: (N, T) [m/s] base speed.
        mask: (N, T) bool, the samples of the segment; rows without samples give NaN / −1.
        goal_xy: (N, 2) [m].
        dt: [s] time between samples.
        yaw, goal_yaw: (N, T) and (N,) [rad]; heading error is reported only when both are given.
        radius: [m] reach tolerance.

    Returns:
        ``final_error`` [m], ``heading_error`` [rad] (|wrapped|, NaN without yaw), ``time_to_reach`` [s]
        (from the segment's first sample; NaN if never reached), ``overshoots`` (int), ``final_speed``
        [m/s], ``final_index`` (int, −1 for an empty segment); all (N,).
    """
    xy, mask = np.asarray(xy, dtype=np.float64), np.asarray(mask, dtype=bool)
    N = xy.shape[0]
    rows = np.arange(N)
    distance = np.linalg.norm(xy - np.asarray(goal_xy, dtype=np.float64)[:, None, :], axis=-1)
    start, end = first_index(mask), last_index(mask)
    present = end >= 0
    safe_end = np.where(present, end, 0)
    reach = first_reach(distance, mask, radius)
    heading = np.full(N, np.nan)
    if yaw is not None and goal_yaw is not None:
        heading = np.abs(wrap_angle(np.asarray(yaw)[rows, safe_end] - np.asarray(goal_yaw)))
        heading = np.where(present, heading, np.nan)
    return {
        "final_error": np.where(present, distance[rows, safe_end], np.nan),
        "heading_error": heading,
        "time_to_reach": np.where(reach >= 0, (reach - start) * dt, np.nan),
        "overshoots": count_exits(distance, mask, radius),
        "final_speed": np.where(present, np.asarray(speed, dtype=np.float64)[rows, safe_end], np.nan),
        "final_index": end,
    }


def goal_success(segment: dict[str, np.ndarray], fell: np.ndarray, radius: float = REACH_RADIUS,
                 heading_tolerance: float | None = None) -> np.ndarray:
    """(N,) bool: the worlds that reached the goal of a segment (:func:`goal_segment_metrics`): no fall, a final
    error below ``radius`` and, with a ``heading_tolerance`` [rad], a final heading error below it."""
    ok = ~np.asarray(fell, dtype=bool) & (segment["final_index"] >= 0) & (segment["final_error"] < radius)
    if heading_tolerance is not None:
        ok &= segment["heading_error"] < heading_tolerance
    return ok


def _nan_stat(values: np.ndarray, stat) -> float | None:
    """``stat`` over the finite values, ``None`` when there is none."""
    return float(stat(values)) if np.isfinite(values).any() else None


def goal_summary(segments: list[dict[str, np.ndarray]], success: np.ndarray, fell: np.ndarray,
                 heading: bool = False) -> dict[str, float | None]:
    """The goal-tracking summary over every (world, goal) pair.

    Args:
        segments: per goal k, the (N,) metrics of :func:`goal_segment_metrics`.
        success: (N, K) bool, :func:`goal_success` of each goal.
        fell: (N,) bool.
        heading: the goals have headings (adds ``heading_error_mean``).

    Returns:
        ``success_rate``, ``final_error_mean`` [m], ``reach_rate`` (the fraction ever inside the reach radius),
        ``time_to_reach_median`` [s], ``overshoots_mean``, ``fall_fraction`` and, with ``heading``,
        ``heading_error_mean`` [rad]; a mean or median without a finite value is ``None``.
    """
    def joined(name: str) -> np.ndarray:
        return np.concatenate([np.asarray(s[name], dtype=np.float64) for s in segments])

    reach_time = joined("time_to_reach")
    summary = {
        "success_rate": float(np.mean(success)),
        "final_error_mean": _nan_stat(joined("final_error"), np.nanmean),
        "reach_rate": float(np.isfinite(reach_time).mean()),
        "time_to_reach_median": _nan_stat(reach_time, np.nanmedian),
        "overshoots_mean": float(np.mean(joined("overshoots"))),
        "fall_fraction": float(np.mean(fell)),
    }
    if heading:
        summary["heading_error_mean"] = _nan_stat(joined("heading_error"), np.nanmean)
    return summary


def time_to_fraction(curve: np.ndarray, fraction: float = SKILL_FRACTION, window: int | None = None) -> dict | None:
    """When a training curve (one value per iteration, NaN where nothing was measured) first reaches
    ``fraction`` of its final level → ``{"index", "final"}``, or ``None`` for a curve without a positive
    final level (nothing learnt to reach a fraction of).

    Both sides are averaged over ``window`` measured values (default: the last 5 % of them, at least one),
    so a single lucky iteration neither sets the final level nor counts as reaching it: ``final`` is the
    mean of the last ``window`` values, and ``index`` the first iteration whose trailing mean of
    ``window`` values is at least ``fraction × final``.
    """
    curve = np.asarray(curve, dtype=np.float64)
    measured = np.flatnonzero(np.isfinite(curve))
    if measured.size == 0:
        return None
    window = window or max(1, measured.size // 20)
    values = curve[measured]
    trailing = np.convolve(values, np.ones(window) / window, mode="valid")  # trailing[k]: values[k:k+window]
    final = float(trailing[-1])
    if final <= 0:
        return None
    reached = np.flatnonzero(trailing >= fraction * final)[0]
    return {"index": int(measured[reached + window - 1]), "final": final}
