"""``csd eval speed``: the episode-mean base speed under skills drawn from the run's prior (the paper's Fig. 2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from csd import metrics
from train.evaluation.loading import CPU_MAX_WORLDS, LoadedRun
from train.evaluation.rollouts import Recorder, base_velocity, rollout_skills, write_json

TRAJECTORIES = {"cuda": 1000, "cpu": CPU_MAX_WORLDS}
"""Default ``--trajectories`` of ``speed`` and ``compare`` by device type (on the CPU: one batch of worlds)."""
MAX_SPEED = 3.0
"""[m/s] the histogram's range is 0 to this (the paper's Fig. 2)."""
BINS = 15


def evaluate_speed(run: LoadedRun, out: Path, trajectories: int = TRAJECTORIES["cuda"], steps: int | None = None,
                   bins: int = BINS, max_speed: float = MAX_SPEED, seed: int = 0,
                   recorder: Recorder | None = None) -> dict:
    """Episode-mean base speed of ``trajectories`` episodes with skills drawn from the run's prior → ``speed.json``,
    ``speed.png``."""
    from tools import plots

    if trajectories <= 0:
        raise ValueError(f"--trajectories must be > 0, got {trajectories}")
    steps = steps or int(run.env.max_episode_length)
    generator = torch.Generator().manual_seed(seed)
    skills = run.prior.sample(trajectories, generator, "cpu")
    r = rollout_skills(run, skills, steps, recorder, "speed")
    mask = r.valid.copy()
    mask[:, 0] = False  # s_0 is the spawn at rest for every skill; s_1 is valid in every world
    speeds = metrics.episode_mean_speed(base_velocity(run, r), mask)
    histogram = metrics.speed_histogram(speeds, 0.0, max_speed, bins)
    result = {
        **run.describe(), "trajectories": trajectories, "steps": steps, "seed": seed,
        **metrics.speed_summary(speeds), "fall_fraction": float(r.fell.mean()),
        "histogram": histogram, "speeds": speeds, "skill_norms": np.linalg.norm(skills.numpy(), axis=1),
    }
    write_json(out / "speed.json", result)
    label = f"{run.config.objective.method} (mean {result['mean']:.2f} m/s)"
    plots.speed_histograms(out / "speed.png", {label: histogram})
    return result
