"""``csd eval coverage``: skills on a circle with magnitudes from R/M to R (the appendix pattern), their latent
and XY paths, the occupied cells and the travelled distances."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from csd import metrics
from csd.env.skills import SkillPrior
from train.evaluation.loading import LoadedRun
from train.evaluation.rollouts import Recorder, base_xy, latents, rollout_skills, write_json

DIRECTIONS, MAGNITUDES = 16, 5
"""The appendix pattern: skill directions × magnitudes."""
CELL = 1.0
"""[m] side of the squares whose count is the coverage (METRA's)."""


def _check_pattern(directions: int, magnitudes: int) -> None:
    if directions <= 0 or magnitudes <= 0:
        raise ValueError(f"--directions and --magnitudes must be > 0, got {directions} and {magnitudes}")


def circle_skills(directions: int, magnitudes: int, radius: float, skill_dim: int) -> torch.Tensor:
    """The appendix pattern: ``directions`` evenly spaced angles × ``magnitudes`` linearly from R/M to R,
    in the first two skill dimensions (a third dimension is 0); (directions · magnitudes, d), magnitude-major."""
    _check_pattern(directions, magnitudes)
    angle = torch.arange(directions) * (2 * math.pi / directions)
    scale = torch.linspace(radius / magnitudes, radius, magnitudes)
    z = torch.zeros(magnitudes, directions, skill_dim)
    z[..., 0] = scale[:, None] * torch.cos(angle)
    z[..., 1] = scale[:, None] * torch.sin(angle)
    return z.reshape(-1, skill_dim)


def pattern_skills(prior: SkillPrior, directions: int, magnitudes: int) -> torch.Tensor:
    """The coverage skills of ``prior``: :func:`circle_skills` on its radius, or for discrete skills each of
    the K one-hot skills in turn, ``directions · magnitudes`` rows either way."""
    if not prior.discrete:
        return circle_skills(directions, magnitudes, prior.radius, prior.width)
    _check_pattern(directions, magnitudes)
    return torch.eye(prior.width)[torch.arange(directions * magnitudes) % prior.width]


def evaluate_coverage(run: LoadedRun, out: Path, directions: int = DIRECTIONS, magnitudes: int = MAGNITUDES,
                      steps: int | None = None, cell: float = CELL, recorder: Recorder | None = None) -> dict:
    """XY coverage of the circle pattern (discrete skills: each skill in turn) → ``coverage.json``,
    ``coverage_xy.png`` and, for continuous skills, ``coverage_skills.png``, for a latent space
    ``coverage_latent.png``. The returned result also holds the XY paths (``xy``, ``valid``) that
    ``coverage.json`` leaves out."""
    from tools import plots

    steps = steps or int(run.env.max_episode_length)
    skills = pattern_skills(run.prior, directions, magnitudes)
    r = rollout_skills(run, skills, steps, recorder, "coverage")
    xy = base_xy(run, r.states)
    distance = metrics.displacement(xy, r.valid)
    phi = latents(run, r.states) if run.latent_space else None
    norms = np.linalg.norm(skills.numpy(), axis=1)
    by_magnitude = {f"{m:.4g}": float(distance[np.isclose(norms, m)].mean()) for m in np.unique(norms.round(6))}
    result = {
        **run.describe(), "steps": steps, "directions": directions, "magnitudes": magnitudes,
        "cell_size": cell, "occupied_cells": metrics.occupied_cells(xy, r.valid, cell),
        "distance_mean": float(distance.mean()), "distance_max": float(distance.max()),
        "distance_by_magnitude": by_magnitude, "fall_fraction": float(r.fell.mean()),
        "skills": skills.numpy(), "distance": distance,
        "latent_displacement": None if phi is None else
        np.linalg.norm(phi[np.arange(len(phi)), metrics.last_index(r.valid)] - phi[:, 0], axis=-1),
    }
    write_json(out / "coverage.json", result)
    z, discrete = skills.numpy(), run.prior.discrete
    if not discrete:
        plots.skills_scatter(out / "coverage_skills.png", z, run.radius)
    if phi is not None:
        plots.trajectories(out / "coverage_latent.png", phi, r.valid, z, run.radius,
                           plots.Panel("latent paths φ(s_t)", "$φ_1$", "$φ_2$"))
    panel = plots.Panel(f"XY base paths ({result['occupied_cells']} cells of {cell:g} m)", "x [m]", "y [m]")
    plots.trajectories(out / "coverage_xy.png", xy, r.valid, z, run.radius, panel, discrete=discrete)
    return result | {"xy": xy, "valid": r.valid}
