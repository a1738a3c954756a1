"""``csd eval goal``: zero-shot goal tracking with z_des = φ(s_des) − φ(s_t) (:mod:`csd.goal`), closed loop or
open loop, goals from a CSV file, a ring or random, single or in sequences."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from csd import metrics
from csd.checks import existing_file
from csd.goal import GoalController
from train.evaluation.loading import LoadedRun, require_latent_space
from train.evaluation.rollouts import (Recorder, Rollout, SkillFn, VideoRecorder, base_velocity, base_xy, base_yaw,
                                       padded, progress, rollout, write_json)

RING, RING_DISTANCE = 8, 2.0
"""The default goals: this many on a circle of this radius [m] around the spawn."""
GOAL_EXTENT = 3.0
"""[m] random goals lie within this distance of the spawn by default."""
GOAL_MIN_DISTANCE = 0.5
"""Random goals lie at least this far from the spawn [m] (twice the reach radius: a goal is never reached at t = 0)."""
CLOSED_LOOP_EPISODES = 3
"""Training episodes each goal gets closed loop by default. A skill is trained to cover its z in one episode, and
z_des is re-aimed at the rest of the way every step, so the distance left decays like exp(−t / t_ep): one episode
leaves 37 % of it, three 5 % (15 cm of a 3 m goal). Open loop, z_des is spent in one episode."""
PLOT_WORLDS = 4
"""Worlds whose position and velocity profiles ``goal_profiles.png`` shows."""


@dataclass(frozen=True)
class GoalSets:
    """Where the goals come from (the flags of ``csd eval goal`` of the same names).

    Attributes:
        goals: a CSV file of goals (:func:`read_goals`), one per world; ``None``: random or ring goals.
        sequence: the file's goals are one sequence for a single world.
        random_goals: this many worlds of ``sequence_length`` random goals (:func:`random_goal_sets`) instead of
            the ring.
        sequence_length: successive random goals per world.
        ring: goals on the ring (:func:`ring_goals`).
        goal_distance: [m] the ring's radius.
        goal_extent: [m] random goals lie within this distance of the spawn.
        seed: of the random goals.
    """

    goals: str | None = None
    sequence: bool = False
    random_goals: int = 0
    sequence_length: int = 1
    ring: int = RING
    goal_distance: float = RING_DISTANCE
    goal_extent: float = GOAL_EXTENT
    seed: int = 0


def goal_steps(episode_length: int, open_loop: bool, goal_time: float | None = None, dt: float = 0.0) -> int:
    """Policy steps (of ``dt`` [s]) given to each goal: ``goal_time`` [s], else :data:`CLOSED_LOOP_EPISODES`
    training episodes of ``episode_length`` steps closed loop and one open loop."""
    if goal_time:
        return max(1, round(goal_time / dt))
    return episode_length * (1 if open_loop else CLOSED_LOOP_EPISODES)


@dataclass(frozen=True)
class GoalTracking:
    """How goals are tracked and judged (the flags of ``csd eval goal`` of the same names).

    Attributes:
        goal_time: [s] given to every goal; ``None``: :func:`goal_steps`' default.
        switch: ``"time"``: the next goal after ``goal_time``; ``"reach"``: as soon as the current one is reached.
        open_loop: keep z_des from the step a goal becomes active.
        reach_radius: [m] the reach tolerance.
        heading_tolerance: [rad] the heading tolerance (3-D skills).
        plot_worlds: worlds whose profiles ``goal_profiles.png`` shows.
    """

    goal_time: float | None = None
    switch: str = "time"
    open_loop: bool = False
    reach_radius: float = metrics.REACH_RADIUS
    heading_tolerance: float = metrics.HEADING_TOLERANCE
    plot_worlds: int = PLOT_WORLDS

    def __post_init__(self) -> None:
        if self.switch not in ("time", "reach"):
            raise ValueError(f"--switch must be 'time' or 'reach', got {self.switch!r}")


def read_goals(path: str | Path) -> np.ndarray:
    """Goals (rows, 2 | 3) from a CSV file with the header ``x,y`` or ``x,y,yaw`` ([m], [m], [rad])."""
    path = existing_file(path, "goal file")
    try:
        # utf-8-sig: the byte-order mark spreadsheet programs write before the header is not part of it.
        text = path.read_text(encoding="utf-8-sig")
        if "\0" in text:
            raise ValueError("it holds NUL bytes")
    except (UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"goal file {path} is not a text CSV file ({e})") from e
    reader = csv.reader(io.StringIO(text, newline=""))
    header = [h.strip() for h in next(reader, [])]
    if header not in (["x", "y"], ["x", "y", "yaw"]):
        raise ValueError(f"goal file {path}: columns must be 'x,y' or 'x,y,yaw', got {','.join(header) or '(none)'}")
    rows = []
    for line, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise ValueError(f"goal file {path}, line {line}: {len(row)} values for the {len(header)} columns {header}")
        try:
            values = [float(c) for c in row]
        except ValueError as e:
            raise ValueError(f"goal file {path}, line {line}: {e}") from e
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"goal file {path}, line {line}: goals must be finite, got {','.join(row)}")
        rows.append(values)
    if not rows:
        raise ValueError(f"goal file {path} has no goals")
    return np.asarray(rows, dtype=np.float32)


def ring_goals(count: int, distance: float, with_yaw: bool) -> np.ndarray:
    """``count`` goals evenly spaced on a circle of ``distance`` [m] around the spawn; the yaw (if any) faces outwards."""
    angle = np.arange(count) * 2 * np.pi / count
    goals = [distance * np.cos(angle), distance * np.sin(angle)] + ([angle] if with_yaw else [])
    return np.stack(goals, axis=1).astype(np.float32)


def random_goal_sets(count: int, length: int, extent: float, with_yaw: bool, seed: int) -> np.ndarray:
    """(count, length, 2 | 3) goals uniform by area in the annulus GOAL_MIN_DISTANCE ≤ ‖g‖ ≤ extent [m] around
    the spawn, yaw uniform in ±π."""
    if not extent > GOAL_MIN_DISTANCE:
        raise ValueError(f"--goal-extent must be > {GOAL_MIN_DISTANCE} m, got {extent}")
    rng = np.random.default_rng(seed)
    r = np.sqrt(rng.uniform(GOAL_MIN_DISTANCE**2, extent**2, size=(count, length)))
    angle = rng.uniform(-np.pi, np.pi, size=(count, length))
    goals = np.stack((r * np.cos(angle), r * np.sin(angle)), axis=2)
    if with_yaw:
        goals = np.concatenate((goals, rng.uniform(-np.pi, np.pi, size=(count, length, 1))), axis=2)
    return goals.astype(np.float32)


def goal_sets(skill_dim: int, has_heading: bool, run_name: str | Path, sets: GoalSets = GoalSets()) -> np.ndarray:
    """The goals of every world, (W, K, c): K successive goals per world, c = 2 (x, y) or 3 (x, y, yaw).

    Headings are drawn/faced only with 3-D skills; a file with yaw needs 3-D skills and a state with a base
    orientation (``has_heading``). W and K do not depend on ``has_heading``.
    """
    with_yaw = skill_dim == 3 and has_heading
    file = sets.goals
    if file is not None:
        goals = read_goals(file)
        if goals.shape[1] == 3 and not with_yaw:
            raise ValueError(f"goal file {file} gives headings (yaw), but {run_name} has {skill_dim}-D skills"
                             f"{'' if has_heading else ' and no base orientation in its state'}; "
                             "headings need 3-D skills")
        return goals[None] if sets.sequence else goals[:, None]
    if sets.random_goals > 0:
        return random_goal_sets(sets.random_goals, sets.sequence_length, sets.goal_extent, with_yaw, sets.seed)
    return ring_goals(sets.ring, sets.goal_distance, with_yaw)[:, None]


def goal_skill_fn(controller: GoalController, goals: torch.Tensor, steps_per_goal: int, switch: str,
                  open_loop: bool, reach_radius: float, position_columns: tuple[int, int]) -> tuple[SkillFn, list]:
    """The skills of goal tracking and the list that collects the goal index (N,) used at each step.

    ``switch="time"``: goal k is active for steps [k·steps_per_goal, (k+1)·steps_per_goal), the last one to the
    end; ``switch="reach"``: a world moves on to its next goal at the first step it is inside ``reach_radius``.
    Open loop: z_des is computed when a goal becomes active and kept.
    """
    N, K = goals.shape[:2]
    rows = torch.arange(N, device=goals.device)
    p0 = position_columns[0]
    index_log: list[torch.Tensor] = []
    held: dict[str, torch.Tensor] = {}

    def fn(t: int, state: torch.Tensor) -> torch.Tensor:
        previous = index_log[-1] if index_log else torch.full((N,), -1, dtype=torch.long, device=goals.device)
        if switch == "time":
            index = torch.full((N,), min(t // steps_per_goal, K - 1), dtype=torch.long, device=goals.device)
        else:
            index = previous.clamp(min=0)
            distance = torch.linalg.vector_norm(state[:, p0:p0 + 2] - goals[rows, index, :2], dim=1)
            index = torch.where((distance < reach_radius) & (index < K - 1) & (previous >= 0), index + 1, index)
        index_log.append(index)
        z = controller(state, goals[rows, index])
        if open_loop:
            changed = index != previous
            z = torch.where(changed[:, None], z, held["z"]) if "z" in held else z
            held["z"] = z
        return z

    return fn, index_log


def _by_turn(entries: list[dict]) -> dict:
    """Success, final and heading error of the goals whose shorter turn from the start passes through yaw ±π, and
    of the others: where a φ tears at ±π (``csd eval axes``), the first are asked for the long way round."""
    out = {}
    for name, through in (("through_pi", True), ("not_through_pi", False)):
        chosen = [e for e in entries if bool(e["turn_through_pi"]) == through]
        mean = (lambda key: float(np.nanmean([e[key] for e in chosen]))) if chosen else (lambda key: None)
        out[name] = {"goals": len(chosen), "success_rate": mean("success"), "final_error_mean": mean("final_error"),
                     "heading_error_mean": mean("heading_error")}
    return out


def _track(run: LoadedRun, goals: np.ndarray, controller: GoalController, steps_per_goal: int, switch: str,
           open_loop: bool, reach_radius: float, recorder: Recorder | None) -> tuple[Rollout, np.ndarray]:
    """The rollouts of every world's goals, in batches of the env's worlds, and the (W, T + 1) active goal index."""
    N, steps = run.env.num_envs, steps_per_goal * goals.shape[1]
    parts, indices = [], []
    starts = range(0, len(goals), N)
    with progress("goal", len(starts), steps, N) as bar:
        for start in starts:
            chunk = goals[start:start + N]
            g = torch.from_numpy(padded(chunk, N)).to(run.device)
            fn, index_log = goal_skill_fn(controller, g, steps_per_goal, switch, open_loop, reach_radius,
                                          run.position_columns)
            if isinstance(recorder, VideoRecorder) and start == 0:
                rows = torch.arange(N, device=g.device)
                recorder.goals = lambda g=g, log=index_log: g[rows, log[-1] if log else 0].cpu().numpy()
            parts.append(rollout(run, steps, fn, recorder if start == 0 else None, bar, start // N).select(len(chunk)))
            log = torch.stack(index_log, 1).cpu().numpy()[: len(chunk)]
            indices.append(np.concatenate((log, log[:, -1:]), axis=1))  # s_T keeps the last step's goal
    return Rollout.concat(parts), np.concatenate(indices)


def evaluate_goal(run: LoadedRun, out: Path, goals: np.ndarray, tracking: GoalTracking = GoalTracking(),
                  recorder: Recorder | None = None) -> dict:
    """Zero-shot goal tracking of goal sets (W, K, c) → ``goal.json``, ``goal_trajectories.png``, ``goal_profiles.png``.

    Every goal is given ``tracking.goal_time``; the rollout lasts K of them. Success of a goal:
    :func:`csd.metrics.goal_success`.
    """
    from tools import plots

    goal_time, switch, open_loop = tracking.goal_time, tracking.switch, tracking.open_loop
    reach_radius, heading_tolerance = tracking.reach_radius, tracking.heading_tolerance
    require_latent_space(run.config, run.path)
    W, K, c = goals.shape
    steps_per_goal = goal_steps(int(run.config.env.episode_length), open_loop, goal_time, run.dt)
    steps = steps_per_goal * K
    if int(run.env.max_episode_length) < steps:
        raise ValueError(f"the env's episodes ({run.env.max_episode_length} steps) are shorter than the {steps} steps "
                         "of the goals; load the run with episode_length >= K · goal steps")
    heading = c == 3
    controller = run.goal_controller(heading)
    r, index = _track(run, goals, controller, steps_per_goal, switch, open_loop, reach_radius, recorder)
    xy = base_xy(run, r.states)
    velocity = base_velocity(run, r)
    speed = np.linalg.norm(velocity, axis=-1)
    yaw = base_yaw(run, r.states) if heading else None

    segments, successes, entries = [], [], []
    for k in range(K):
        m = metrics.goal_segment_metrics(xy, speed, r.valid & (index == k), goals[:, k, :2], r.dt, yaw,
                                         goals[:, k, 2] if heading else None, reach_radius)
        ok = metrics.goal_success(m, r.fell, reach_radius, heading_tolerance if heading else None)
        segments.append(m)
        successes.append(ok)
        turn = {}
        if heading:
            start = yaw[np.arange(W), np.argmax(index == k, axis=1)]
            turn = {"start_yaw": start, "turn_through_pi": metrics.turns_through_pi(start, goals[:, k, 2])}
        for w in range(W):
            entries.append({"world": w, "goal_index": k, "goal": goals[w, k], "fell": bool(r.fell[w]),
                            "success": bool(ok[w]), **{name: v[w] for name, v in m.items() if name != "final_index"},
                            **{name: v[w] for name, v in turn.items()}})
    summary = metrics.goal_summary(segments, np.stack(successes, 1), r.fell, heading)
    if heading:
        summary["by_turn"] = _by_turn(entries)
    result = {
        **run.describe(), "worlds": W, "goals_per_world": K, "steps_per_goal": steps_per_goal, "steps": steps,
        "switch": switch, "open_loop": open_loop, "reach_radius": reach_radius,
        "heading_tolerance": heading_tolerance if heading else None, "summary": summary,
        # φ(g) − φ(s) = 0 at every step: a constant φ gave the policy no goal at all.
        "constant_latent": not np.any(r.skills), "goals": entries,
    }
    write_json(out / "goal.json", result)
    skills = np.concatenate((r.skills, r.skills[:, -1:]), axis=1)  # s_T shown with the last step's skill
    plots.goal_trajectories(out / "goal_trajectories.png", xy, r.valid, skills, goals, run.radius, reach_radius, yaw)
    n = min(tracking.plot_worlds, W)
    active_goal = goals[np.arange(n)[:, None], index[:n]]
    heading_error = metrics.wrap_angle(yaw[:n] - active_goal[..., 2]) if heading else None
    plots.goal_profiles(out / "goal_profiles.png", np.arange(steps + 1) * r.dt, xy[:n], velocity[:n],
                        active_goal[..., :2], r.valid[:n], [f"world {w}" for w in range(n)], heading_error)
    return result
