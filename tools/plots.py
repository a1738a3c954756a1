"""Figures of the evaluation (matplotlib, Agg backend, PNG files). Inputs are numpy arrays; nothing here runs an env.

Colours of skills follow the appendix figure: hue = direction of z in its first two dimensions, brightness =
‖z‖ / R, so the same skill has the same colour in the skill, latent and XY panels. Discrete (one-hot) skills
get one colour each.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.colors import hsv_to_rgb  # noqa: E402

DPI = 120


@dataclass(frozen=True)
class Panel:
    """The title and axis labels of a plot panel, and ``extent``, ±axis limits where given."""

    title: str
    xlabel: str
    ylabel: str
    extent: float | None = None


def skill_colors(z: np.ndarray, radius: float, discrete: bool = False) -> np.ndarray:
    """RGB (M, 3) of skills (M, d): hue from the angle of z[:, :2], value from ‖z‖ / radius (floored at 0.25);
    ``discrete`` one-hot skills: colour k of the tab10 cycle for skill k."""
    z = np.asarray(z, dtype=np.float64)
    if discrete:
        return np.asarray(plt.get_cmap("tab10").colors)[np.argmax(z, axis=1) % 10]
    hue = (np.arctan2(z[:, 1], z[:, 0]) / (2 * np.pi)) % 1.0
    value = np.clip(np.linalg.norm(z, axis=1) / radius, 0.0, 1.0) * 0.75 + 0.25
    return hsv_to_rgb(np.stack((hue, np.full_like(hue, 0.9), value), axis=1))


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def speed_histograms(path: Path, histograms: dict[str, dict], title: str = "episode-mean base speed") -> Path:
    """Density bars per label over the same bins (the paper's Fig. 2); ``histograms[label]`` has ``edges``, ``density``."""
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for i, (label, h) in enumerate(histograms.items()):
        edges = np.asarray(h["edges"])
        ax.stairs(h["density"], edges, fill=True, alpha=0.45, label=label, color=f"C{i}")
        ax.stairs(h["density"], edges, color=f"C{i}")
    ax.set_xlabel("mean base speed [m/s]")
    ax.set_ylabel("density [s/m]")
    ax.set_title(title)
    ax.legend()
    return _save(fig, path)


def skills_scatter(path: Path, skills: np.ndarray, radius: float) -> Path:
    """The evaluated skills in their first two dimensions, on the skill disc."""
    fig, ax = plt.subplots(figsize=(4, 4))
    ax.add_patch(plt.Circle((0, 0), radius, fill=False, color="0.6", ls="--"))
    ax.scatter(skills[:, 0], skills[:, 1], c=skill_colors(skills, radius), s=14)
    ax.set_aspect("equal")
    ax.set_xlabel("$z_1$")
    ax.set_ylabel("$z_2$")
    ax.set_title("skills")
    return _save(fig, path)


def _lines(ax, paths: np.ndarray, mask: np.ndarray, colors: np.ndarray) -> None:
    for p, m, c in zip(paths, mask, colors):
        ax.plot(p[m, 0], p[m, 1], color=c, lw=0.9)
        ax.plot(p[m, 0][-1:], p[m, 1][-1:], "o", color=c, ms=2)


def _trajectory_panel(ax, paths: np.ndarray, mask: np.ndarray, skills: np.ndarray, radius: float, panel: Panel,
                      discrete: bool) -> None:
    _lines(ax, np.asarray(paths)[..., :2], np.asarray(mask, dtype=bool), skill_colors(skills, radius, discrete))
    ax.set_aspect("equal")
    if panel.extent is not None:
        ax.set_xlim(-panel.extent, panel.extent)
        ax.set_ylim(-panel.extent, panel.extent)
    ax.set_xlabel(panel.xlabel)
    ax.set_ylabel(panel.ylabel)
    ax.set_title(panel.title)
    ax.grid(alpha=0.3)


def trajectories(path: Path, paths: np.ndarray, mask: np.ndarray, skills: np.ndarray, radius: float, panel: Panel,
                 discrete: bool = False) -> Path:
    """Trajectories (M, T, ≥2) over their first two columns, one colour per skill."""
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    _trajectory_panel(ax, paths, mask, skills, radius, panel, discrete)
    return _save(fig, path)


def xy_comparison(path: Path, runs: dict[str, dict], extent: float) -> Path:
    """The XY base paths of several runs side by side on one fixed ±``extent`` [m] scale (the paper's XY
    comparison figure); ``runs[label]`` has ``xy`` (M, T, 2), ``valid`` (M, T), ``skills`` (M, d), ``radius``
    and ``discrete``."""
    fig, axes = plt.subplots(1, len(runs), figsize=(3.6 * len(runs), 3.8), squeeze=False)
    for ax, (label, r) in zip(axes[0], runs.items()):
        _trajectory_panel(ax, r["xy"], r["valid"], r["skills"], r["radius"], Panel(label, "x [m]", "y [m]", extent),
                          r["discrete"])
    return _save(fig, path)


def goal_trajectories(path: Path, xy: np.ndarray, mask: np.ndarray, skills: np.ndarray, goals: np.ndarray,
                      radius: float, reach_radius: float, yaw: np.ndarray | None = None) -> Path:
    """XY paths (N, T, 2) coloured along the way by the direction of the skill in use (N, T, d), goals (N, K, 2 | 3)
    as crosses with their reach circle, goal headings as red arrows and, with the base ``yaw`` (N, T) [rad], the
    heading each path ends with as a blue arrow (the paper's heading-tracking figure)."""
    fig, ax = plt.subplots(figsize=(5, 5))
    mask = np.asarray(mask, dtype=bool)
    yaw = None if yaw is None else np.asarray(yaw)
    for i, (p, m, z) in enumerate(zip(xy, mask, skills)):
        p, z = p[m], z[m]
        if len(p) < 2:
            continue
        segments = np.stack((p[:-1], p[1:]), axis=1)
        ax.add_collection(LineCollection(segments, colors=skill_colors(z[:-1], radius), lw=1.3))
        ax.plot(p[0, 0], p[0, 1], "ko", ms=3)
        if yaw is not None:
            end = yaw[i, m][-1]
            ax.arrow(p[-1, 0], p[-1, 1], 0.4 * np.cos(end), 0.4 * np.sin(end), color="b", width=0.02,
                     length_includes_head=True)
    flat = goals.reshape(-1, goals.shape[-1])
    for g in np.unique(flat, axis=0):
        ax.add_patch(plt.Circle((g[0], g[1]), reach_radius, fill=False, color="0.3", lw=0.8))
        ax.plot(g[0], g[1], "kx", ms=6)
        if len(g) == 3:
            ax.arrow(g[0], g[1], 0.4 * np.cos(g[2]), 0.4 * np.sin(g[2]), color="r", width=0.02, length_includes_head=True)
    ax.autoscale()
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("goal tracking (colour: skill direction)")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def goal_profiles(path: Path, time: np.ndarray, position: np.ndarray, velocity: np.ndarray, goal: np.ndarray,
                  mask: np.ndarray, labels: list[str], heading_error: np.ndarray | None = None) -> Path:
    """Base position (top) and base velocity (below it) over time for a few worlds (the paper's quantitative
    figure), and the heading error in a third panel when given.

    Args:
        time: (T,) [s].
        position: (n, T, 2) [m] base x, y (world-origin frame).
        velocity: (n, T, k) [m/s] base linear velocity (base frame for the ANYmal).
        goal: (n, T, 2) [m] the goal active at each sample (dotted).
        mask: (n, T) bool, valid samples.
        labels: one per world.
        heading_error: (n, T) [rad] base yaw minus the active goal's yaw, wrapped to [−π, π).
    """
    n = position.shape[0]
    rows = 2 if heading_error is None else 3
    fig, axes = plt.subplots(rows, 1, figsize=(7, 2.75 * rows), sharex=True)
    axis_names = "xyz"
    for i in range(n):
        m = np.asarray(mask[i], dtype=bool)
        for a in range(2):
            style = "-" if a == 0 else "--"
            axes[0].plot(time[m], position[i, m, a], style, color=f"C{i}", label=f"{labels[i]} {axis_names[a]}")
            axes[0].plot(time[m], goal[i, m, a], ":", color=f"C{i}", lw=1.5, alpha=0.7)
        for a in range(min(velocity.shape[-1], 3)):
            axes[1].plot(time[m], velocity[i, m, a], ["-", "--", "-."][a], color=f"C{i}",
                         label=f"{labels[i]} v{axis_names[a]}")
        if heading_error is not None:
            t, e = time[m], heading_error[i, m]
            cut = np.flatnonzero(np.abs(np.diff(e)) > np.pi) + 1  # a wrap past ±π: a gap, not a vertical line
            axes[2].plot(np.insert(t, cut, np.nan), np.insert(e, cut, np.nan), color=f"C{i}", label=labels[i])
    axes[0].set_ylabel("base position [m]\n(dotted: goal)")
    axes[1].set_ylabel("base velocity [m/s]")
    if heading_error is not None:
        axes[2].set_ylabel("heading error [rad]")
        axes[2].set_ylim(-np.pi, np.pi)
    axes[-1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=3)
    return _save(fig, path)


def distance_curves(path: Path, curves: dict[str, dict], tags: tuple[str, str]) -> Path:
    """Mean (left) and max (right) travelled distance per episode against env steps, one line per run
    (the appendix figure); ``curves[label]`` has ``env_steps`` and each of ``tags``."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharex=True)
    for i, (label, c) in enumerate(curves.items()):
        for ax, tag in zip(axes, tags):
            y = np.asarray(c[tag], dtype=float)
            ok = np.isfinite(y)  # NaN: an iteration in which no episode ended
            ax.plot(np.asarray(c["env_steps"])[ok], y[ok], color=f"C{i}", label=label)
    for ax, name in zip(axes, ("mean", "max")):
        ax.set_xlabel("env steps")
        ax.set_ylabel(f"{name} travelled distance [m]")
        ax.grid(alpha=0.3)
    axes[0].legend()
    return _save(fig, path)


def comparison(path: Path, histograms: dict[str, dict], table: dict[str, dict[str, float]], columns: list[str]) -> Path:
    """One figure for several runs: speed densities (left) and one bar chart per metric in ``columns``."""
    labels = list(table)
    fig, axes = plt.subplots(1, 1 + len(columns), figsize=(4.2 * (1 + len(columns)), 3.5))
    axes = np.atleast_1d(axes)
    for i, (label, h) in enumerate(histograms.items()):
        axes[0].stairs(h["density"], np.asarray(h["edges"]), fill=True, alpha=0.4, color=f"C{i}", label=label)
    axes[0].set_xlabel("mean base speed [m/s]")
    axes[0].set_ylabel("density [s/m]")
    axes[0].legend()
    for ax, col in zip(axes[1:], columns):
        values = [np.nan if table[label].get(col) is None else table[label][col] for label in labels]
        ax.bar(labels, [np.nan_to_num(v) for v in values], color=[f"C{i}" for i in range(len(labels))])
        ax.set_title(col)
        ax.grid(alpha=0.3, axis="y")
    return _save(fig, path)
