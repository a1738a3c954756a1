"""``csd eval compare`` (speed, coverage and goal metrics of several checkpoints side by side) and ``csd eval
curves`` (the travelled distance over training, from the runs' TensorBoard logs)."""

from __future__ import annotations

import math
import shlex
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from csd import metrics
from csd.config import TrainConfig, command_line, load
from train.evaluation.coverage import DIRECTIONS, MAGNITUDES, evaluate_coverage
from train.checkpoint import read_checkpoint, run_config
from train.evaluation.goal import RING, RING_DISTANCE, GoalTracking, evaluate_goal, goal_steps, ring_goals
from train.evaluation.loading import open_run
from train.evaluation.rollouts import write_json
from train.evaluation.speed import BINS, MAX_SPEED, TRAJECTORIES, evaluate_speed
from train.run_dir import CONFIG, CURVE_TAGS, EVENTS, ITERATION_TAG, TIME_TAGS, revisions

COMPARE_COLUMNS = ("speed_mean", "speed_std", "slow_fraction", "occupied_cells", "distance_mean", "distance_max",
                   "goal_success_rate", "goal_final_error", "goal_overshoots")
SUMMARY_COLUMNS: dict[str, str] = {
    "episode/length_mean": "episode length [steps]",
    "episode/fall_fraction": "falls",
    CURVE_TAGS[0]: "distance [m]",
    "Policy/mean_std": "action std",
    "Skill/weighted_intrinsic_reward": "w·r_int",
    "Skill/extrinsic_reward": "r_ext",
    "episode_reward/joint_vel_limits": "joint_vel_limits",
    "Skill/skill_error": "skill_error",
    "Skill/skill_error_ratio": "skill_error / ‖z‖²",
    "Skill/encoder_live_units": "φ live units",
}
"""The training scalars of ``curves.md`` (each averaged over a run's last iterations), with their headings."""


def _check_labels(labels: list[str], items: list[str], what: str, hint: str = "") -> None:
    if len(labels) != len(items):
        raise ValueError(f"--labels: {len(labels)} labels for {len(items)} {what}")
    if len(set(labels)) != len(labels):
        raise ValueError(f"--labels must be distinct, got {labels}{hint}")


@dataclass(frozen=True)
class Comparison:
    """How ``csd eval compare`` runs each checkpoint (its flags of the same names).

    Attributes:
        device: cuda:N, cpu or auto.
        num_envs: parallel worlds; ``None``: as many as the largest evaluation needs, up to the run's.
        steps: policy steps per rollout and per ring goal; ``None``: the run's episode, and for the goals
            :func:`train.evaluation.goal.goal_steps`' closed-loop default.
        trajectories: speed episodes per run.
        xy: also ``compare_xy.png``, the coverage XY paths of every run on one fixed ±``xy_extent`` scale, as the
            paper's XY comparison.
        xy_extent: [m] that scale; ``None``: the farthest any run got from the origin, rounded up to the metre.
    """

    device: str = "auto"
    num_envs: int | None = None
    steps: int | None = None
    trajectories: int = TRAJECTORIES["cuda"]
    xy: bool = False
    xy_extent: float | None = None


def compare(checkpoints: list[str], labels: list[str] | None, out: Path, how: Comparison = Comparison()) -> dict:
    """Speed, coverage and (ring) goal metrics of each checkpoint → ``compare.json`` (with the speed histograms
    over one range), ``compare.png``, and one folder of per-run results per label. Runs without a latent space
    (ASE, CASSI, DOMiNiC) have no goal metrics. Each checkpoint is loaded once, into as many worlds as its largest
    evaluation needs.
    """
    from tools import plots

    device, num_envs, steps, trajectories, xy_extent = how.device, how.num_envs, how.steps, how.trajectories, how.xy_extent

    labels = labels or [Path(c).parent.name or Path(c).stem for c in checkpoints]
    _check_labels(labels, checkpoints, "checkpoints")
    if xy_extent is not None and not xy_extent > 0:
        raise ValueError(f"--xy-extent must be > 0, got {xy_extent}")
    ring = ring_goals(RING, RING_DISTANCE, False)[:, None]
    table, speeds, paths = {}, {}, {}
    for label, checkpoint in zip(labels, checkpoints):
        loaded = read_checkpoint(checkpoint)
        rollout = steps or run_config(loaded, checkpoint).env.episode_length
        goal_rollout = steps or goal_steps(rollout, open_loop=False)
        run = open_run(checkpoint, device, num_envs, max(trajectories, DIRECTIONS * MAGNITUDES, len(ring)),
                       max(rollout, goal_rollout), loaded)
        speed = evaluate_speed(run, out / label, trajectories, rollout)
        coverage = evaluate_coverage(run, out / label, steps=rollout)
        paths[label] = {"xy": coverage["xy"], "valid": coverage["valid"], "skills": coverage["skills"],
                        "radius": run.radius, "discrete": run.prior.discrete}
        goal = {"success_rate": None, "final_error_mean": None, "overshoots_mean": None}
        if run.latent_space:
            goal = evaluate_goal(run, out / label, ring, GoalTracking(goal_time=goal_rollout * run.dt))["summary"]
        del run
        speeds[label] = speed["speeds"]
        table[label] = {
            "checkpoint": checkpoint, "method": speed["method"], "speed_mean": speed["mean"], "speed_std": speed["std"],
            "slow_fraction": speed["fraction_below"], "occupied_cells": coverage["occupied_cells"],
            "distance_mean": coverage["distance_mean"], "distance_max": coverage["distance_max"],
            "goal_success_rate": goal["success_rate"], "goal_final_error": goal["final_error_mean"],
            "goal_overshoots": goal["overshoots_mean"],
        }
    # one range for all: the fastest run's, so that the densities compare bin by bin
    histograms = metrics.speed_histograms(speeds, 0.0, MAX_SPEED, BINS)
    result = {"columns": list(COMPARE_COLUMNS), "table": table, "speed_histograms": histograms}
    if how.xy:
        if xy_extent is None:
            reached = [np.linalg.norm(p["xy"][p["valid"]], axis=-1).max(initial=0.0) for p in paths.values()]
            xy_extent = float(max(1.0, math.ceil(max(reached))))
        result["xy_extent"] = xy_extent
        plots.xy_comparison(out / "compare_xy.png", paths, xy_extent)
    write_json(out / "compare.json", result)
    plots.comparison(out / "compare.png", histograms, table, ["occupied_cells", "distance_mean", "goal_success_rate"])
    print(format_table(table))
    return result


def format_table(table: dict[str, dict]) -> str:
    """The comparison as aligned text, one row per run."""
    cols = list(COMPARE_COLUMNS)
    rows = [["run", *cols]]
    for label, row in table.items():
        rows.append([label, *("-" if row.get(c) is None else f"{row[c]:.3g}" for c in cols)])
    widths = [max(len(r[i]) for r in rows) for i in range(len(cols) + 1)]
    return "\n".join("  ".join(v.rjust(w) for v, w in zip(r, widths)) for r in rows)


def read_curves(run_dir: str | Path, tags: tuple[str, ...] = CURVE_TAGS) -> dict:
    """Scalars ``tags`` of a run's TensorBoard log against env steps → ``{"env_steps": (n,), tag: (n,)}``, over
    every logged iteration: NaN where no episode ended in an iteration (``no_episode_end`` counts those).

    Env steps per iteration are ``num_envs × num_steps_per_env`` of the run's ``config.json`` (one process;
    a torchrun run logs rank 0's worlds only). A run resumed in several pieces has several event files:
    they are read together, and a later file's value wins for an iteration logged twice.
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir = Path(run_dir)
    cfg = load(TrainConfig, run_dir / CONFIG, legacy=True)
    events = sorted(run_dir.glob(EVENTS), key=lambda f: f.stat().st_mtime)
    if not events:
        raise FileNotFoundError(f"{run_dir}: no TensorBoard event file ({EVENTS})")
    values: dict[str, dict[int, float]] = {tag: {} for tag in (*tags, ITERATION_TAG, *TIME_TAGS)}
    for event in tqdm(events, desc=f"curves: {run_dir.name}", unit="file", dynamic_ncols=True):
        acc = EventAccumulator(str(event), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in set(values) & set(acc.Tags()["scalars"]):
            values[tag].update({e.step: e.value for e in acc.Scalars(tag)})
    iterations = sorted(set().union(*(v.keys() for v in values.values())))
    if not iterations:
        raise ValueError(f"{run_dir}: its TensorBoard log has no csd training scalars ({ITERATION_TAG}, {', '.join(tags)})")
    if not values[tags[0]]:
        raise ValueError(f"{run_dir}: no episode ended in its {len(iterations)} logged iterations, so there are no "
                         f"travelled distances yet (episodes of {cfg.env.episode_length} steps, "
                         f"{cfg.ppo.num_steps_per_env} steps per iteration)")
    frames = cfg.env.num_envs * cfg.ppo.num_steps_per_env
    curves = {"iterations": iterations, "env_steps": (np.asarray(iterations) + 1) * frames, "method": cfg.objective.method,
              "no_episode_end": sum(i not in values[tags[0]] for i in iterations)}
    for tag in tags:
        curves[tag] = np.asarray([values[tag].get(i, np.nan) for i in iterations])
    # Training time without what runs between chunks of a resumed run (NaN from a log without the times).
    seconds = sum(np.asarray([values[tag].get(i, np.nan) for i in iterations]) for tag in TIME_TAGS)
    curves["wall_s"] = np.cumsum(seconds)
    return curves


def time_to_skills(curves: dict, tag: str = CURVE_TAGS[0]) -> dict | None:
    """The iteration, env steps and training seconds at which a run's ``tag`` curve first reaches
    :data:`csd.metrics.SKILL_FRACTION` of its final level (:func:`csd.metrics.time_to_fraction`)."""
    reached = metrics.time_to_fraction(curves[tag])
    if reached is None:
        return None
    i = reached["index"]
    return {"fraction": metrics.SKILL_FRACTION, "tag": tag, "final": reached["final"], "iteration": curves["iterations"][i],
            "env_steps": int(curves["env_steps"][i]), "wall_s": float(curves["wall_s"][i])}


def provenance(run_dir: str | Path, curves: dict) -> dict:
    """Where a run's numbers come from: the revision of its start and of every resumed chunk (``git.json``,
    ``resumes.json``), a ``csd train`` command with the flags of its ``config.json`` that differ from the
    defaults, and how long and how fast it trained (``curves`` of :func:`read_curves`)."""
    run_dir = Path(run_dir)
    cfg = load(TrainConfig, run_dir / CONFIG, legacy=True)
    try:
        command = shlex.join(["csd", "train", *command_line(cfg)])
    except ValueError:
        command = shlex.join(["csd", "train", "--config", str(run_dir / CONFIG)])
    steps, seconds = int(curves["env_steps"][-1]), float(curves["wall_s"][-1])
    timed = math.isfinite(seconds) and seconds > 0
    return {"revisions": revisions(run_dir), "command": command, "iterations": int(curves["iterations"][-1]) + 1,
            "env_steps": steps, "training_minutes": seconds / 60 if timed else None,
            "env_steps_per_s": steps / seconds if timed else None}


def summary(curves: dict, last: int) -> dict[str, float]:
    """Each :data:`SUMMARY_COLUMNS` scalar of :func:`read_curves` averaged over the last ``last`` iterations
    that logged it (NaN where none did)."""
    out = {}
    for tag in SUMMARY_COLUMNS:
        values = curves[tag][np.isfinite(curves[tag])][-last:]
        out[tag] = float(values.mean()) if values.size else math.nan
    return out


def summary_table(curves: dict[str, dict]) -> str:
    """A Markdown table of the runs' :func:`summary`, a row per run."""
    lines = ["| run | iterations | " + " | ".join(SUMMARY_COLUMNS.values()) + " |",
             "|---" * (len(SUMMARY_COLUMNS) + 2) + "|"]
    for label, c in curves.items():
        cells = " | ".join(f"{c['summary'][tag]:.3g}" for tag in SUMMARY_COLUMNS)
        lines.append(f"| {label} | {len(c['iterations'])} | {cells} |")
    return "\n".join(lines) + "\n"


def training_curves(run_dirs: list[str], labels: list[str] | None, out: Path, last: int = 10) -> dict:
    """Travelled-distance curves of several runs, with each run's :func:`provenance` → ``curves.json``,
    ``curves.png``, and the training scalars averaged over each run's ``last`` iterations → ``curves.md``."""
    from tools import plots

    if last <= 0:
        raise ValueError(f"--last must be > 0, got {last}")
    labels = labels or [Path(r).resolve().name for r in run_dirs]
    _check_labels(labels, run_dirs, "runs", " (runs in folders of one name need --labels)")
    tags = CURVE_TAGS + tuple(t for t in SUMMARY_COLUMNS if t not in CURVE_TAGS)
    curves = {label: read_curves(run, tags) for label, run in zip(labels, run_dirs)}
    for run, c in zip(run_dirs, curves.values()):
        c["time_to_skills"] = time_to_skills(c)
        c["run"] = provenance(run, c)
        c["summary"] = summary(c, last)
    write_json(out / "curves.json", curves)
    (out / "curves.md").write_text(summary_table(curves))
    plots.distance_curves(out / "curves.png", curves, CURVE_TAGS)
    return curves
