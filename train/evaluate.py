"""``csd eval``: a trained checkpoint turned into the paper's results, as JSON and PNG files.

Commands (each takes ``--checkpoint``, ``--device``, ``--out DIR``, ``--num-envs``, ``--steps``):

* ``speed``: N trajectories with skills drawn from the run's skill prior; histogram of the episode-mean base
  speed over 0–3 m/s (the paper's Fig. 2), its mean, std and the fraction below 0.5 m/s.
* ``coverage``: skills on a circle with magnitudes from R/M to R (the appendix pattern; discrete skills: each
  in turn); the skills, the latent paths φ(s_t), the XY base paths; occupied 1 m × 1 m cells and travelled
  distances.
* ``goal``: zero-shot goal tracking with z_des = φ(s_des) − φ(s_t) (:mod:`csd.goal`), closed loop (or
  ``--open-loop``), goals from a CSV file, a ring or random, single or in sequences (ours, lsd and metra).
* ``compare``: speed, coverage and goal metrics of several checkpoints in one table and one figure; ``--xy``
  their XY paths on one shared scale.
* ``curves``: the mean and max travelled distance per episode over training (env steps), from the runs'
  TensorBoard logs (the appendix figure), several runs in one figure.
* ``export``: policy, encoder and goal-tracking controller to ONNX and TorchScript (:mod:`csd.export`), and an
  inference-only checkpoint that the other commands read.

Everything about the env (ANYmal-C or the point mass) and the networks comes from the checkpoint. All
worlds run in parallel; more trajectories than worlds run in successive batches. A rollout is one
episode: the env is built with ``episode_length = --steps``, so no world times out early, and samples
after a world's episode ended (a fall) are masked out of every metric.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import functools
import importlib.util
import io
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from rsl_rl.env import VecEnv
from rsl_rl.models import MLPModel
from tensordict import TensorDict
from torch import nn
from tqdm import tqdm

from csd import metrics
from csd.checks import check_device, existing_file, writable_folder
from csd.config import TrainConfig, load, report_cpu_defaults
from csd.goal import GoalController
from csd.objectives import objective_class, skill_prior
from csd.skills import SkillPrior
from csd.envs import ANYMAL, build_env, policy_dt
from train.checkpoint import env_of, read_checkpoint, run_config
from train.runner import ITERATION_TAG

CPU_MAX_WORLDS = 64
"""Default cap on parallel worlds on the CPU (on CUDA the cap is the run's ``num_envs``)."""
TRAJECTORIES = {"cuda": 1000, "cpu": CPU_MAX_WORLDS}
"""Default ``--trajectories`` of ``speed`` and ``compare`` by device type (on the CPU: one batch of worlds)."""
RECORD_SUFFIXES = (".usd", ".usda", ".usdc")

SkillFn = Callable[[int, torch.Tensor], torch.Tensor | None]
"""``fn(step, state)`` → the skills (N, d) to use from this step on, or ``None`` to keep the current ones."""


# --------------------------------------------------------------------------------------------------
# Checkpoints


@dataclass
class LoadedRun:
    """A checkpoint ready for inference: its config, an env of its kind and the deterministic actor and φ.

    Attributes:
        path: the checkpoint file.
        config: the run's resolved :class:`TrainConfig`.
        kind: ``"anymal"`` or ``"pointmass"``.
        env: the env (``num_envs`` worlds, episodes of ``env.max_episode_length`` steps).
        actor: the policy (``actor(obs)`` is the deterministic action).
        encoder: the method's encoder (φ for ours, lsd and metra).
        device: torch (and warp) device.
        iteration: training iterations of the checkpoint.
    """

    path: Path
    config: TrainConfig
    kind: str
    env: VecEnv
    actor: MLPModel
    encoder: nn.Module
    device: str
    iteration: int

    @property
    def prior(self) -> SkillPrior:
        """The run's skill distribution (a checkpoint from before skill priors: the paper's disc)."""
        return skill_prior(self.config.skill, self.config.objective.method)

    @property
    def skill_dim(self) -> int:
        """The width of z (the number of skills for discrete skills)."""
        return self.prior.width

    @property
    def radius(self) -> float:
        return self.prior.radius

    @property
    def latent_space(self) -> bool:
        """Whether φ maps states into a latent space whose displacements are skills (Ours, LSD, METRA)."""
        return objective_class(self.config.objective.method).latent_space

    @property
    def dt(self) -> float:
        return float(self.env.dt)

    @property
    def position_columns(self) -> tuple[int, int]:
        s = self.env.state_slices[self.env.position_field]
        return s.start, s.stop

    @property
    def quat_columns(self) -> tuple[int, int] | None:
        if self.env.heading_field is None:
            return None
        s = self.env.state_slices[self.env.heading_field]
        return s.start, s.stop

    @property
    def policy_dim(self) -> int:
        """Width of the policy observation without z."""
        return int(self.env.get_observations()["policy"].shape[-1]) - self.skill_dim

    def describe(self) -> dict:
        c = self.config
        return {"checkpoint": str(self.path), "iteration": self.iteration, "method": c.objective.method,
                "prior": c.skill.skill_prior, "skill_distribution": self.prior.distribution,
                "encoder_input": c.skill.encoder_input,
                "variant": c.variant, "env": self.kind, "skill_dim": self.skill_dim, "skill_radius": self.radius,
                "device": self.device, "num_envs": int(self.env.num_envs), "dt": self.dt}


def resolve_device(device: str) -> str:
    if device == "auto":
        return "cuda:0" if torch.cuda.is_available() else "cpu"
    return check_device(device, "--device")


def load_run(checkpoint: str | Path, device: str = "auto", num_envs: int | None = None,
             episode_length: int | None = None) -> LoadedRun:
    """Build the env of a checkpoint's run (``num_envs`` worlds, episodes of ``episode_length`` steps; defaults:
    the run's) and load the actor and φ into it. A checkpoint whose networks do not fit the env it describes is
    refused with the mismatching fields named (``SkillRunner.load``)."""
    from train.runner import SkillRunner

    path = Path(checkpoint)
    loaded = read_checkpoint(path)
    cfg = run_config(loaded, path)
    device = resolve_device(device)
    n = int(num_envs if num_envs is not None else cfg.env.num_envs)
    length = int(episode_length if episode_length is not None else cfg.env.episode_length)
    if n <= 0 or length <= 0:
        raise ValueError(f"--num-envs and --steps must be > 0, got {n} and {length}")
    env_cfg = dataclasses.replace(cfg.env, num_envs=n, episode_length=length)
    cfg = dataclasses.replace(cfg, env=env_cfg, device=device)
    kind, settings = env_of(loaded)
    env = build_env(cfg, device, kind, settings)
    env.set_skill_sampler(SkillWriter(torch.zeros(n, skill_prior(cfg.skill, cfg.objective.method).width, device=device)))
    # rsl-rl prints the networks when it builds them; evaluation output stays the results alone.
    with contextlib.redirect_stdout(io.StringIO()):
        runner = SkillRunner(env, cfg, None, device)
    runner.load(path, load_cfg={"actor": True, "encoder": True}, loaded=loaded)
    runner.alg.eval_mode()
    return LoadedRun(path, cfg, kind, env, runner.alg.get_policy(), runner.alg.encoder, device, int(loaded.get("iter", 0)))


# --------------------------------------------------------------------------------------------------
# Rollouts


class SkillWriter:
    """Skill hook that writes the skills it holds (``self.z``, (N, d)) into the env's z for the masked worlds.

    Installing it with ``env.set_skill_sampler`` writes all worlds and re-packs the observations at once,
    which is how an evaluation sets z every step without resetting a world; worlds that reset
    mid-rollout get the same skills again.
    """

    def __init__(self, z: torch.Tensor) -> None:
        self.z = z

    def __call__(self, reset_mask: torch.Tensor, z: torch.Tensor) -> None:
        z.copy_(torch.where(reset_mask[:, None].to(torch.bool), self.z.to(z.dtype), z))


def set_skills(env: VecEnv, writer: SkillWriter, z: torch.Tensor) -> TensorDict:
    """Write ``z`` (N, d) into every world's skill and return the re-packed observations."""
    writer.z = z
    env.set_skill_sampler(writer)
    return env.get_observations()


class UsdRecorder:
    """Time-sampled USD of the Newton scene through ``newton.viewer.ViewerUSD``, one frame per policy step."""

    def __init__(self, path: str | Path, run: LoadedRun) -> None:
        if run.kind != ANYMAL:
            raise ValueError(f"--record {path}: recording needs the Newton scene (the ANYmal env); "
                             f"{run.path} is a point-mass run")
        from newton.viewer import ViewerUSD

        self.path = Path(path)
        self.scene = run.env.scene
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.viewer = ViewerUSD(str(path), fps=max(1, round(1.0 / run.dt)), num_frames=None)
            self.viewer.set_model(self.scene.model)
        except Exception as e:
            raise ValueError(f"--record {path}: cannot write the USD file: {e}") from e

    def frame(self, time: float) -> None:
        self.viewer.begin_frame(time)
        self.viewer.log_state(self.scene.state)
        self.viewer.end_frame()

    def close(self) -> None:
        self.viewer.close()


@dataclass
class Rollout:
    """One batch of episodes, on the host.

    Attributes:
        states: (N, T + 1, S) float32 raw states s_0 … s_T (s_{t+1} is the successor before any reset).
        skills: (N, T, d) float32 skill in use at each step.
        valid: (N, T + 1) bool, False from the first sample after a world's episode ended.
        fell: (N,) bool, the episode ended before the last step (a termination, not a time-out).
        dt: [s] policy step.
    """

    states: np.ndarray
    skills: np.ndarray
    valid: np.ndarray
    fell: np.ndarray
    dt: float

    def select(self, count: int) -> Rollout:
        return Rollout(self.states[:count], self.skills[:count], self.valid[:count], self.fell[:count], self.dt)

    @staticmethod
    def concat(parts: list[Rollout]) -> Rollout:
        return Rollout(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("states", "skills", "valid", "fell")),
                       parts[0].dt)


def _restart(run: LoadedRun) -> TensorDict:
    if run.kind == ANYMAL:
        run.env.reset_all()
        return run.env.get_observations()
    return run.env.reset()


def progress(desc: str, batches: int, steps: int, worlds: int) -> tqdm:
    """The progress bar (on stderr) of ``batches`` rollouts of ``steps`` steps in ``worlds`` worlds."""
    return tqdm(total=batches * steps, desc=f"{desc}: {batches} batch{'es' if batches > 1 else ''} of {worlds} worlds",
                unit="step", dynamic_ncols=True)


def rollout(run: LoadedRun, steps: int, skill_fn: SkillFn, recorder: UsdRecorder | None = None,
            bar: tqdm | None = None) -> Rollout:
    """One episode of ``steps`` policy steps in every world from a fresh reset; ``skill_fn`` sets the skills;
    ``bar`` advances by one per step."""
    env, N = run.env, run.env.num_envs
    writer = SkillWriter(torch.zeros(N, run.skill_dim, device=run.device))
    with torch.inference_mode():
        obs = _restart(run)
        states, skills, valid = [obs["state"].clone()], [], [torch.ones(N, dtype=torch.bool, device=run.device)]
        alive = torch.ones(N, dtype=torch.bool, device=run.device)
        fell = torch.zeros(N, dtype=torch.bool, device=run.device)
        if recorder is not None:
            recorder.frame(0.0)
        for t in range(steps):
            z = skill_fn(t, obs["state"])
            if z is not None:
                obs = set_skills(env, writer, z)
            skills.append(obs["skill"].clone())
            obs, _, dones, extras = env.step(run.actor(obs))
            states.append(extras["next_state"].clone())
            valid.append(alive.clone())
            done = dones > 0
            time_out = extras["time_outs"] > 0
            fell |= done & ~time_out & alive
            alive &= ~done
            if recorder is not None:
                recorder.frame((t + 1) * run.dt)
            if bar is not None:
                bar.update()
        return Rollout(
            torch.stack(states, 1).float().cpu().numpy(), torch.stack(skills, 1).float().cpu().numpy(),
            torch.stack(valid, 1).cpu().numpy(), fell.cpu().numpy(), run.dt,
        )


def rollout_skills(run: LoadedRun, skills: torch.Tensor, steps: int, recorder: UsdRecorder | None = None,
                   desc: str = "rollouts") -> Rollout:
    """Episodes with fixed skills (M, d), in batches of the env's worlds (the last batch is padded), under a
    progress bar named ``desc``."""
    N, parts = run.env.num_envs, []
    starts = range(0, skills.shape[0], N)
    with progress(desc, len(starts), steps, N) as bar:
        for start in starts:
            chunk = skills[start:start + N]
            padded = torch.cat((chunk, skills[: N - chunk.shape[0]]), 0) if chunk.shape[0] < N else chunk
            z = padded.to(run.device)
            parts.append(rollout(run, steps, lambda t, state, z=z: z if t == 0 else None,
                                 recorder if start == 0 else None, bar).select(chunk.shape[0]))
    return Rollout.concat(parts)


def _columns(states: np.ndarray, s: slice | tuple[int, int]) -> np.ndarray:
    a, b = (s.start, s.stop) if isinstance(s, slice) else s
    return states[..., a:b]


def base_xy(run: LoadedRun, states: np.ndarray) -> np.ndarray:
    """(…, 2) [m] base x, y (world-origin frame) of raw states."""
    p0, _ = run.position_columns
    return states[..., p0:p0 + 2]


def base_velocity(run: LoadedRun, r: Rollout) -> np.ndarray:
    """(N, T + 1, k) [m/s]: the ANYmal's base linear velocity (base frame), the point mass's finite-differenced velocity."""
    if "base_lin_vel" in run.env.state_slices:
        return _columns(r.states, run.env.state_slices["base_lin_vel"])
    p = _columns(r.states, run.position_columns)
    v = np.zeros_like(p)
    v[:, 1:] = (p[:, 1:] - p[:, :-1]) / r.dt
    return v


def base_yaw(run: LoadedRun, states: np.ndarray) -> np.ndarray | None:
    q = run.quat_columns
    return metrics.yaw_of_quat(_columns(states, q)) if q is not None else None


def latents(run: LoadedRun, states: np.ndarray, batch: int = 65536) -> np.ndarray:
    """φ of raw states (…, S) → (…, d), evaluated on the run's device in batches."""
    flat = states.reshape(-1, states.shape[-1])
    out = []
    with torch.inference_mode():
        for i in range(0, flat.shape[0], batch):
            out.append(run.encoder(torch.from_numpy(flat[i:i + batch]).to(run.device)).float().cpu().numpy())
    return np.concatenate(out).reshape(*states.shape[:-1], -1)


# --------------------------------------------------------------------------------------------------
# Results files


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_json(path: Path, data: dict) -> Path:
    """JSON with NaN/inf written as null (plain JSON has no NaN)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_jsonable(data), indent=2) + "\n")
    return path


# --------------------------------------------------------------------------------------------------
# speed


def evaluate_speed(run: LoadedRun, out: Path, trajectories: int = 1000, steps: int | None = None, bins: int = 15,
                   max_speed: float = 3.0, seed: int = 0, recorder: UsdRecorder | None = None) -> dict:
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


# --------------------------------------------------------------------------------------------------
# coverage


def circle_skills(directions: int, magnitudes: int, radius: float, skill_dim: int) -> torch.Tensor:
    """The appendix pattern: ``directions`` evenly spaced angles × ``magnitudes`` linearly from R/M to R,
    in the first two skill dimensions (a third dimension is 0); (directions · magnitudes, d), magnitude-major."""
    if directions <= 0 or magnitudes <= 0:
        raise ValueError(f"--directions and --magnitudes must be > 0, got {directions} and {magnitudes}")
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
    if directions <= 0 or magnitudes <= 0:
        raise ValueError(f"--directions and --magnitudes must be > 0, got {directions} and {magnitudes}")
    return torch.eye(prior.width)[torch.arange(directions * magnitudes) % prior.width]


def evaluate_coverage(run: LoadedRun, out: Path, directions: int = 16, magnitudes: int = 5, steps: int | None = None,
                      cell: float = 1.0, recorder: UsdRecorder | None = None) -> dict:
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
        plots.trajectories(out / "coverage_latent.png", phi, r.valid, z, run.radius, "latent paths φ(s_t)", "$φ_1$",
                           "$φ_2$")
    plots.trajectories(out / "coverage_xy.png", xy, r.valid, z, run.radius,
                       f"XY base paths ({result['occupied_cells']} cells of {cell:g} m)", "x [m]", "y [m]",
                       discrete=discrete)
    return result | {"xy": xy, "valid": r.valid}


# --------------------------------------------------------------------------------------------------
# goal


def require_latent_space(cfg: TrainConfig, checkpoint: str | Path) -> None:
    """A ValueError naming the method unless the run's φ is a latent space to invert (goal tracking, export)."""
    method = cfg.objective.method
    if not objective_class(method).latent_space:
        kind = "discrete skills" if skill_prior(cfg.skill, method).discrete else "encoder of transitions, not states,"
        raise ValueError(f"{checkpoint} is a {method} run, whose {kind} give no latent space φ to invert for goal "
                         "tracking (ours, lsd and metra have one)")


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


GOAL_MIN_DISTANCE = 0.5
"""Random goals lie at least this far from the spawn [m] (twice the reach radius: a goal is never reached at t = 0)."""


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


def goal_sets(skill_dim: int, has_heading: bool, run_name: str | Path, file: str | None = None, sequence: bool = False,
              random: int = 0, sequence_length: int = 1, ring: int = 8, distance: float = 2.0, extent: float = 3.0,
              seed: int = 0) -> np.ndarray:
    """The goals of every world, (W, K, c): K successive goals per world, c = 2 (x, y) or 3 (x, y, yaw).

    A file's rows are one goal per world, or with ``sequence`` one sequence for a single world; ``random``
    draws that many worlds of ``sequence_length`` goals; otherwise ``ring`` goals at ``distance``. Headings
    are drawn/faced only with 3-D skills; a file with yaw needs 3-D skills and a state with a base orientation
    (``has_heading``).
    """
    with_yaw = skill_dim == 3 and has_heading
    if file is not None:
        goals = read_goals(file)
        if goals.shape[1] == 3 and not with_yaw:
            raise ValueError(f"goal file {file} gives headings (yaw), but {run_name} has {skill_dim}-D skills"
                             f"{'' if has_heading else ' and no base orientation in its state'}; "
                             "headings need 3-D skills")
        return goals[None] if sequence else goals[:, None]
    if random > 0:
        return random_goal_sets(random, sequence_length, extent, with_yaw, seed)
    return ring_goals(ring, distance, with_yaw)[:, None]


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


def evaluate_goal(run: LoadedRun, out: Path, goals: np.ndarray, goal_time: float | None = None, switch: str = "time",
                  open_loop: bool = False, reach_radius: float = metrics.REACH_RADIUS, heading_tolerance: float = 0.26,
                  recorder: UsdRecorder | None = None, plot_worlds: int = 4) -> dict:
    """Zero-shot goal tracking of goal sets (W, K, c) → ``goal.json``, ``goal_trajectories.png``, ``goal_profiles.png``.

    Every goal is given ``goal_time`` seconds (default: one training episode, the time a skill is trained to
    take); the rollout lasts K of them. Success of a goal: no fall, final error < ``reach_radius`` and, with a
    goal heading, final heading error < ``heading_tolerance`` [rad].
    """
    from tools import plots

    if switch not in ("time", "reach"):
        raise ValueError(f"--switch must be 'time' or 'reach', got {switch!r}")
    require_latent_space(run.config, run.path)
    W, K, c = goals.shape
    steps_per_goal = max(1, round(goal_time / run.dt)) if goal_time else int(run.config.env.episode_length)
    steps = steps_per_goal * K
    if int(run.env.max_episode_length) < steps:
        raise ValueError(f"the env's episodes ({run.env.max_episode_length} steps) are shorter than the {steps} steps "
                         "of the goals; load the run with episode_length >= K · goal steps")
    controller = GoalController(run.encoder, run.position_columns, run.quat_columns if c == 3 else None, run.radius,
                                run.prior.distribution == "sphere")
    N = run.env.num_envs
    parts, indices = [], []
    starts = range(0, W, N)
    with progress("goal", len(starts), steps, N) as bar:
        for start in starts:
            chunk = goals[start:start + N]
            padded = np.concatenate((chunk, np.repeat(chunk[:1], N - len(chunk), 0))) if len(chunk) < N else chunk
            g = torch.from_numpy(padded).to(run.device)
            fn, index_log = goal_skill_fn(controller, g, steps_per_goal, switch, open_loop, reach_radius,
                                          run.position_columns)
            parts.append(rollout(run, steps, fn, recorder if start == 0 else None, bar).select(len(chunk)))
            log = torch.stack(index_log, 1).cpu().numpy()[: len(chunk)]
            indices.append(np.concatenate((log, log[:, -1:]), axis=1))  # s_T keeps the last step's goal
    r = Rollout.concat(parts)
    index = np.concatenate(indices)
    xy = base_xy(run, r.states)
    velocity = base_velocity(run, r)
    speed = np.linalg.norm(velocity, axis=-1)
    yaw = base_yaw(run, r.states)

    entries, successes = [], []
    for k in range(K):
        mask = r.valid & (index == k)
        m = metrics.goal_segment_metrics(xy, speed, mask, goals[:, k, :2], r.dt, yaw if c == 3 else None,
                                         goals[:, k, 2] if c == 3 else None, reach_radius)
        ok = (~r.fell) & (m["final_index"] >= 0) & (m["final_error"] < reach_radius)
        if c == 3:
            ok &= m["heading_error"] < heading_tolerance
        successes.append(ok)
        for w in range(W):
            entries.append({"world": w, "goal_index": k, "goal": goals[w, k], "fell": bool(r.fell[w]),
                            "success": bool(ok[w]), **{name: v[w] for name, v in m.items() if name != "final_index"}})
    success = np.stack(successes, 1)
    final_error = np.array([e["final_error"] for e in entries], dtype=np.float64)
    reach_time = np.array([e["time_to_reach"] for e in entries], dtype=np.float64)
    heading_error = np.array([e["heading_error"] for e in entries], dtype=np.float64)
    summary = {
        "success_rate": float(success.mean()),
        "final_error_mean": float(np.nanmean(final_error)) if np.isfinite(final_error).any() else None,
        "reach_rate": float(np.isfinite(reach_time).mean()),
        "time_to_reach_median": float(np.nanmedian(reach_time)) if np.isfinite(reach_time).any() else None,
        "overshoots_mean": float(np.mean([e["overshoots"] for e in entries])),
        "fall_fraction": float(r.fell.mean()),
    }
    if c == 3:
        summary["heading_error_mean"] = float(np.nanmean(heading_error)) if np.isfinite(heading_error).any() else None
    result = {
        **run.describe(), "worlds": W, "goals_per_world": K, "steps_per_goal": steps_per_goal, "steps": steps,
        "switch": switch, "open_loop": open_loop, "reach_radius": reach_radius,
        "heading_tolerance": heading_tolerance if c == 3 else None, "summary": summary, "goals": entries,
    }
    write_json(out / "goal.json", result)
    skills = np.concatenate((r.skills, r.skills[:, -1:]), axis=1)  # s_T shown with the last step's skill
    plots.goal_trajectories(out / "goal_trajectories.png", xy, r.valid, skills, goals, run.radius, reach_radius)
    n = min(plot_worlds, W)
    active_goal = goals[np.arange(W)[:, None], index][..., :2]
    plots.goal_profiles(out / "goal_profiles.png", np.arange(steps + 1) * r.dt, xy[:n], velocity[:n], active_goal[:n],
                        r.valid[:n], [f"world {w}" for w in range(n)])
    return result


# --------------------------------------------------------------------------------------------------
# compare and export


COMPARE_COLUMNS = ("speed_mean", "speed_std", "slow_fraction", "occupied_cells", "distance_mean", "distance_max",
                   "goal_success_rate", "goal_final_error", "goal_overshoots")


def compare(checkpoints: list[str], labels: list[str] | None, out: Path, device: str = "auto",
            num_envs: int | None = None, steps: int | None = None, trajectories: int = 1000, xy: bool = False,
            xy_extent: float | None = None) -> dict:
    """Speed, coverage and (ring) goal metrics of each checkpoint → ``compare.json``, ``compare.png``, and one
    folder of per-run results per label. Runs without a latent space (ASE, CASSI, DOMiNiC) have no goal metrics.

    ``xy``: also ``compare_xy.png``, the coverage XY paths of every run on one fixed ±``xy_extent`` [m] scale
    (default: the farthest any run got from the origin, rounded up to the metre), as the paper's XY comparison.
    """
    from tools import plots

    labels = labels or [Path(c).parent.name or Path(c).stem for c in checkpoints]
    if len(labels) != len(checkpoints):
        raise ValueError(f"--labels: {len(labels)} labels for {len(checkpoints)} checkpoints")
    if len(set(labels)) != len(labels):
        raise ValueError(f"--labels must be distinct, got {labels}")
    if xy_extent is not None and not xy_extent > 0:
        raise ValueError(f"--xy-extent must be > 0, got {xy_extent}")
    table, histograms, paths = {}, {}, {}
    for label, checkpoint in zip(labels, checkpoints):
        speed_run = open_run(checkpoint, device, num_envs, trajectories, steps)
        speed = evaluate_speed(speed_run, out / label, trajectories, steps)
        del speed_run
        cov_run = open_run(checkpoint, device, num_envs, 16 * 5, steps)
        coverage = evaluate_coverage(cov_run, out / label, steps=steps)
        paths[label] = {"xy": coverage["xy"], "valid": coverage["valid"], "skills": coverage["skills"],
                        "radius": cov_run.radius, "discrete": cov_run.prior.discrete}
        latent_space = cov_run.latent_space
        del cov_run
        goal = {"success_rate": None, "final_error_mean": None, "overshoots_mean": None}
        if latent_space:
            ring = ring_goals(8, 2.0, False)[:, None]
            goal_steps = steps or None
            goal_run = open_run(checkpoint, device, num_envs, len(ring), goal_steps)
            goal = evaluate_goal(goal_run, out / label, ring,
                                 goal_time=goal_steps * goal_run.dt if goal_steps else None)["summary"]
            del goal_run
        histograms[label] = speed["histogram"]
        table[label] = {
            "checkpoint": checkpoint, "method": speed["method"], "speed_mean": speed["mean"], "speed_std": speed["std"],
            "slow_fraction": speed["fraction_below"], "occupied_cells": coverage["occupied_cells"],
            "distance_mean": coverage["distance_mean"], "distance_max": coverage["distance_max"],
            "goal_success_rate": goal["success_rate"], "goal_final_error": goal["final_error_mean"],
            "goal_overshoots": goal["overshoots_mean"],
        }
    result = {"columns": list(COMPARE_COLUMNS), "table": table}
    if xy:
        if xy_extent is None:
            reached = [np.linalg.norm(p["xy"][p["valid"]], axis=-1).max(initial=0.0) for p in paths.values()]
            xy_extent = float(max(1.0, math.ceil(max(reached))))
        result["xy_extent"] = xy_extent
        plots.xy_comparison(out / "compare_xy.png", paths, xy_extent)
    write_json(out / "compare.json", result)
    plots.comparison(out / "compare.png", histograms, table, ["occupied_cells", "distance_mean", "goal_success_rate"])
    print(format_table(table))
    return result


CURVE_TAGS = ("episode/distance_mean", "episode/distance_max")


def read_curves(run_dir: str | Path, tags: tuple[str, ...] = CURVE_TAGS) -> dict:
    """Scalars ``tags`` of a run's TensorBoard log against env steps → ``{"env_steps": (n,), tag: (n,)}``, over
    every logged iteration: NaN where no episode ended in an iteration (``no_episode_end`` counts those).

    Env steps per iteration are ``num_envs × num_steps_per_env`` of the run's ``config.json`` (one process;
    a torchrun run logs rank 0's worlds only). A run resumed in several pieces has several event files:
    they are read together, and a later file's value wins for an iteration logged twice.
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir = Path(run_dir)
    cfg = load(TrainConfig, run_dir / "config.json")
    events = sorted(run_dir.glob("events.out.tfevents.*"), key=lambda f: f.stat().st_mtime)
    if not events:
        raise FileNotFoundError(f"{run_dir}: no TensorBoard event file (events.out.tfevents.*)")
    values: dict[str, dict[int, float]] = {tag: {} for tag in (*tags, ITERATION_TAG)}
    for event in tqdm(events, desc=f"curves: {run_dir.name}", unit="file", dynamic_ncols=True):
        acc = EventAccumulator(str(event), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in set(values) & set(acc.Tags()["scalars"]):
            values[tag].update({e.step: e.value for e in acc.Scalars(tag)})
    iterations = sorted(set().union(*(v.keys() for v in values.values())))
    if not iterations:
        raise ValueError(f"{run_dir}: its TensorBoard log has no csd training scalars ({ITERATION_TAG}, {', '.join(tags)})")
    if not any(values[tag] for tag in tags):
        raise ValueError(f"{run_dir}: no episode ended in its {len(iterations)} logged iterations, so there are no "
                         f"travelled distances yet (episodes of {cfg.env.episode_length} steps, "
                         f"{cfg.ppo.num_steps_per_env} steps per iteration)")
    frames = cfg.env.num_envs * cfg.ppo.num_steps_per_env
    curves = {"env_steps": (np.asarray(iterations) + 1) * frames, "method": cfg.objective.method,
              "no_episode_end": sum(i not in values[tags[0]] for i in iterations)}
    for tag in tags:
        curves[tag] = np.asarray([values[tag].get(i, np.nan) for i in iterations])
    return curves


def training_curves(run_dirs: list[str], labels: list[str] | None, out: Path) -> dict:
    """Travelled-distance curves of several runs → ``curves.json``, ``curves.png``."""
    from tools import plots

    labels = labels or [Path(r).resolve().name for r in run_dirs]
    if len(labels) != len(run_dirs):
        raise ValueError(f"--labels: {len(labels)} labels for {len(run_dirs)} runs")
    if len(set(labels)) != len(labels):
        raise ValueError(f"--labels must be distinct, got {labels} (runs in folders of one name need --labels)")
    curves = {label: read_curves(run) for label, run in zip(labels, run_dirs)}
    write_json(out / "curves.json", curves)
    plots.distance_curves(out / "curves.png", curves, CURVE_TAGS)
    return curves


def format_table(table: dict[str, dict]) -> str:
    """The comparison as aligned text, one row per run."""
    cols = list(COMPARE_COLUMNS)
    rows = [["run", *cols]]
    for label, row in table.items():
        rows.append([label, *("-" if row.get(c) is None else f"{row[c]:.3g}" for c in cols)])
    widths = [max(len(r[i]) for r in rows) for i in range(len(cols) + 1)]
    return "\n".join("  ".join(v.rjust(w) for v, w in zip(r, widths)) for r in rows)


INFERENCE_KEYS = ("actor_state_dict", "encoder_state_dict", "lagrange_state_dict", "iter", "infos", "csd", "config",
                  "env", "env_cfg")
"""What ``csd eval`` reads of a checkpoint (the critic, optimiser and random states are for training only)."""


def inference_checkpoint(src: str | Path, dst: str | Path) -> Path:
    """Write the inference part of checkpoint ``src`` to ``dst`` (about a fifth of its size): every ``csd eval``
    command reads it as it reads ``src``, training cannot resume from it."""
    loaded = read_checkpoint(src)
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    torch.save({k: v for k, v in loaded.items() if k in INFERENCE_KEYS}, dst)
    return dst


def export_run(run: LoadedRun, out: Path) -> dict:
    """ONNX + TorchScript of the policy, φ and the goal-tracking controller (see :mod:`csd.export`), and the
    inference checkpoint (``inference.pt``, :func:`inference_checkpoint`)."""
    from csd.export import ExportSpec, export

    require_latent_space(run.config, run.path)
    if run.kind == ANYMAL:
        from robots import get_robot

        offset = tuple(float(q) for q in get_robot(run.config.env.scene.robot).nominal_q)
        scale, name = run.config.env.control.action_scale, "joint_targets"
    else:
        offset, scale, name = (0.0,) * int(run.env.num_actions), 1.0, "actions"
    spec = ExportSpec(run.policy_dim, int(run.env.get_observations()["state"].shape[-1]), run.skill_dim, run.radius,
                      run.position_columns, run.quat_columns, offset, scale, name, run.prior.distribution == "sphere")
    info = export(run.actor, run.encoder, spec, out)
    info |= run.describe()
    info["inference_checkpoint"] = inference_checkpoint(run.path, out / "inference.pt").name
    write_json(out / "export.json", info)
    return info


# --------------------------------------------------------------------------------------------------
# Command line


def open_run(checkpoint: str, device: str, num_envs: int | None, count: int, steps: int | None) -> LoadedRun:
    """:func:`load_run` with as many worlds as rollouts (capped by the run's ``num_envs``, or by
    :data:`CPU_MAX_WORLDS` on the CPU) unless ``num_envs`` is given."""
    device = resolve_device(device)
    if num_envs is None:
        loaded = read_checkpoint(checkpoint)
        cap = int(loaded["config"]["env"]["num_envs"]) if device != "cpu" else CPU_MAX_WORLDS
        num_envs = max(1, min(count, cap))
    return load_run(checkpoint, device, num_envs, steps)


def _out(args: argparse.Namespace, default: Path | None = None) -> Path:
    """The command's output folder (``--out``, else ``default``, else ``<run>/eval``), made and checked
    before the command's rollouts, so none is lost to a folder that cannot be written; the device and
    the checkpoint are checked first, so a wrong one leaves no folder behind, and the folders it makes
    are noted in ``args.made_folders`` for :func:`_command` to remove again after an error."""
    if getattr(args, "device", None):
        resolve_device(args.device)
    for checkpoint in [args.checkpoint] if getattr(args, "checkpoint", None) else getattr(args, "checkpoints", []):
        existing_file(checkpoint, "checkpoint")
    folder = Path(args.out) if args.out else default or Path(args.checkpoint).resolve().parent / "eval"
    made = [p for p in (folder, *folder.parents) if not p.exists()]
    folder = writable_folder(folder, "--out" if args.out else "the output folder (--out)")
    args.made_folders = made
    return folder


def _command(func: Callable[[argparse.Namespace], None]) -> Callable[[argparse.Namespace], None]:
    """An eval command with the checks and defaults every command shares: ``--record`` checked before any
    work, CPU-sized defaults for the flags not given, and no empty output folder left behind by an error."""

    @functools.wraps(func)
    def run(args: argparse.Namespace) -> None:
        record = getattr(args, "record", None)
        if record:
            if Path(record).suffix not in RECORD_SUFFIXES:
                raise ValueError(f"--record {record}: a USD file name ends in {', '.join(RECORD_SUFFIXES)}")
            writable_folder(Path(record).resolve().parent, "--record", create=False)
        if getattr(args, "trajectories", 0) is None:
            kind = torch.device(resolve_device(args.device)).type
            args.trajectories = TRAJECTORIES[kind]
            if kind == "cpu":
                report_cpu_defaults(f"csd eval {args.eval_command} on the CPU", {"--trajectories": args.trajectories})
        try:
            func(args)
        except BaseException:
            for folder in getattr(args, "made_folders", []):  # innermost first; a folder with results stays
                if any(folder.iterdir()):
                    break
                folder.rmdir()
            raise

    return run


@contextlib.contextmanager
def _recording(path: str | None, run: LoadedRun):
    recorder = UsdRecorder(path, run) if path else None
    try:
        yield recorder
    finally:
        if recorder is not None:
            recorder.close()
            print(f"wrote {recorder.path}")


def _speed(args: argparse.Namespace) -> None:
    out = _out(args)
    run = open_run(args.checkpoint, args.device, args.num_envs, args.trajectories, args.steps)
    with _recording(args.record, run) as rec:
        r = evaluate_speed(run, out, args.trajectories, args.steps, args.bins, seed=args.seed, recorder=rec)
    print(f"speed: mean {r['mean']:.3f} m/s, std {r['std']:.3f}, below {r['slow_threshold']} m/s: "
          f"{r['fraction_below']:.1%} ({r['trajectories']} trajectories) → {out}")


def _coverage(args: argparse.Namespace) -> None:
    out = _out(args)
    run = open_run(args.checkpoint, args.device, args.num_envs, args.directions * args.magnitudes, args.steps)
    with _recording(args.record, run) as rec:
        r = evaluate_coverage(run, out, args.directions, args.magnitudes, args.steps, args.cell, rec)
    print(f"coverage: {r['occupied_cells']} cells, distance mean {r['distance_mean']:.2f} m, "
          f"max {r['distance_max']:.2f} m → {out}")


def _goal(args: argparse.Namespace) -> None:
    loaded = read_checkpoint(args.checkpoint)
    cfg, (kind, settings) = run_config(loaded, args.checkpoint), env_of(loaded)
    require_latent_space(cfg, args.checkpoint)
    goals = goal_sets(cfg.skill.skill_dim, kind == ANYMAL, args.checkpoint, args.goals, args.sequence,
                      args.random_goals, args.sequence_length, args.ring, args.goal_distance, args.goal_extent, args.seed)
    dt = policy_dt(cfg, kind, settings)
    steps_per_goal = max(1, round(args.goal_time / dt)) if args.goal_time else cfg.env.episode_length
    if args.steps:
        steps_per_goal = max(1, args.steps // goals.shape[1])
    out = _out(args)
    run = open_run(args.checkpoint, args.device, args.num_envs, goals.shape[0], steps_per_goal * goals.shape[1])
    with _recording(args.record, run) as rec:
        r = evaluate_goal(run, out, goals, steps_per_goal * run.dt, args.switch, args.open_loop,
                          args.reach_radius, args.heading_tolerance, rec)
    s = r["summary"]
    err = "-" if s["final_error_mean"] is None else f"{s['final_error_mean']:.3f} m"
    print(f"goal: success {s['success_rate']:.1%}, final error {err}, overshoots {s['overshoots_mean']:.2f}, "
          f"falls {s['fall_fraction']:.1%} → {out}")


def _compare(args: argparse.Namespace) -> None:
    out = _out(args, Path("eval-compare"))
    compare(args.checkpoints, args.labels, out, args.device, args.num_envs, args.steps, args.trajectories, args.xy,
            args.xy_extent)


def _curves(args: argparse.Namespace) -> None:
    out = _out(args, Path("eval-curves"))
    curves = training_curves(args.runs, args.labels, out)
    for label, c in curves.items():
        mean, top = (v[np.isfinite(v)][-1] for v in (c[CURVE_TAGS[0]], c[CURVE_TAGS[1]]))
        print(f"{label}: {len(c['env_steps'])} iterations ({c['no_episode_end']} with no finished episode), "
              f"{c['env_steps'][-1]:.3g} env steps, last distance mean {mean:.2f} m, max {top:.2f} m")
    print(f"→ {out}")


def _export(args: argparse.Namespace) -> None:
    missing = [name for name in ("onnx", "onnxruntime") if importlib.util.find_spec(name) is None]
    if missing:
        raise ValueError(f"csd eval export needs the package{'s' if len(missing) > 1 else ''} {' and '.join(missing)}: "
                         f"pip install {' '.join(missing)}")
    require_latent_space(run_config(read_checkpoint(args.checkpoint), args.checkpoint), args.checkpoint)
    out = _out(args, Path(args.checkpoint).resolve().parent / "export")
    run = load_run(args.checkpoint, args.device, 1)
    info = export_run(run, out)
    worst = max(info["onnx_max_abs_error"].values())
    print(f"exported policy, encoder and goal policy to {out} (ONNX vs torch max |Δ| {worst:.2e})")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``csd eval`` command tree."""
    ev = sub.add_parser("eval", help="evaluate a checkpoint: speed, coverage, goal tracking, comparison, export")
    ev_sub = ev.add_subparsers(dest="eval_command", required=True)

    def common(p: argparse.ArgumentParser, checkpoint: bool = True) -> None:
        if checkpoint:
            p.add_argument("--checkpoint", required=True, help="checkpoint file (model_<k>.pt of a run)")
        p.add_argument("--device", default="auto", help="cuda:N, cpu, or auto (default: auto)")
        p.add_argument("--out", default=None, help="output folder (default: <run>/eval)")
        p.add_argument("--num-envs", type=int, default=None,
                       help=f"parallel worlds (default: one per rollout, up to the run's num_envs; {CPU_MAX_WORLDS} on CPU)")
        p.add_argument("--steps", type=int, default=None, help="policy steps per rollout (default: the run's episode)")

    def record(p: argparse.ArgumentParser) -> None:
        p.add_argument("--record", default=None, metavar="FILE.usd",
                       help="write the (first batch of the) rollout as time-sampled USD (ANYmal env only)")

    sp = ev_sub.add_parser("speed", help="histogram of the episode-mean base speed under uniform skills (Fig. 2)")
    common(sp)
    record(sp)
    sp.add_argument("--trajectories", type=int, default=None,
                    help=f"episodes (default: {TRAJECTORIES['cuda']}; {TRAJECTORIES['cpu']} on the CPU)")
    sp.add_argument("--bins", type=int, default=15, help="equal bins over 0–3 m/s (default: 15)")
    sp.add_argument("--seed", type=int, default=0, help="seed of the skill draws (default: 0)")
    sp.set_defaults(func=_speed)

    cv = ev_sub.add_parser("coverage", help="skills on a circle with varying magnitude: paths, cells, distances")
    common(cv)
    record(cv)
    cv.add_argument("--directions", type=int, default=16, help="skill directions (default: 16)")
    cv.add_argument("--magnitudes", type=int, default=5, help="magnitudes from R/M to R (default: 5)")
    cv.add_argument("--cell", type=float, default=1.0, help="coverage cell size [m] (default: 1)")
    cv.set_defaults(func=_coverage)

    gl = ev_sub.add_parser("goal", help="zero-shot goal tracking with z_des = φ(s_des) − φ(s_t)")
    common(gl)
    record(gl)
    gl.add_argument("--goals", default=None, help="CSV file with header x,y or x,y,yaw (default: a ring of goals)")
    gl.add_argument("--sequence", action="store_true", help="the file's goals are one sequence for one world")
    gl.add_argument("--random-goals", type=int, default=0, help="this many worlds with random goals instead")
    gl.add_argument("--sequence-length", type=int, default=1, help="successive random goals per world (default: 1)")
    gl.add_argument("--ring", type=int, default=8, help="goals on the default ring (default: 8)")
    gl.add_argument("--goal-distance", type=float, default=2.0, help="ring radius [m] (default: 2)")
    gl.add_argument("--goal-extent", type=float, default=3.0, help=f"random goals within this distance of the spawn (and beyond {GOAL_MIN_DISTANCE} m) [m] (default: 3)")
    gl.add_argument("--goal-time", type=float, default=None, help="seconds per goal (default: one training episode)")
    gl.add_argument("--switch", choices=("time", "reach"), default="time",
                    help="next goal after --goal-time, or as soon as the current one is reached (default: time)")
    gl.add_argument("--open-loop", action="store_true", help="keep z_des from the step a goal becomes active")
    gl.add_argument("--reach-radius", type=float, default=metrics.REACH_RADIUS, help="reach tolerance [m] (default: 0.25)")
    gl.add_argument("--heading-tolerance", type=float, default=0.26, help="heading tolerance [rad] (default: 0.26)")
    gl.add_argument("--seed", type=int, default=0, help="seed of random goals (default: 0)")
    gl.set_defaults(func=_goal)

    cp = ev_sub.add_parser("compare", help="speed, coverage and goal metrics of several checkpoints side by side")
    cp.add_argument("--checkpoints", nargs="+", required=True, help="checkpoint files")
    cp.add_argument("--labels", nargs="+", default=None, help="one label per checkpoint (default: run folder names)")
    cp.add_argument("--trajectories", type=int, default=None,
                    help=f"speed episodes per run (default: {TRAJECTORIES['cuda']}; {TRAJECTORIES['cpu']} on the CPU)")
    cp.add_argument("--xy", action="store_true",
                    help="also compare_xy.png: every run's coverage XY paths on one fixed, shared axis scale")
    cp.add_argument("--xy-extent", type=float, default=None,
                    help="± axis limit of compare_xy.png [m] (default: the farthest any run got from the origin, rounded up)")
    common(cp, checkpoint=False)
    cp.set_defaults(func=_compare)

    cu = ev_sub.add_parser("curves", help="mean and max travelled distance over training, from the runs' logs")
    cu.add_argument("--runs", nargs="+", required=True, help="run directories (with config.json and TensorBoard logs)")
    cu.add_argument("--labels", nargs="+", default=None, help="one label per run (default: folder names)")
    cu.add_argument("--out", default=None, help="output folder (default: eval-curves)")
    cu.set_defaults(func=_curves)

    ex = ev_sub.add_parser("export", help="policy, encoder and goal controller to ONNX and TorchScript")
    ex.add_argument("--checkpoint", required=True, help="checkpoint file")
    ex.add_argument("--device", default="cpu", help="device to load on (exports are CPU; default: cpu)")
    ex.add_argument("--out", default=None, help="output folder (default: <run>/export)")
    ex.set_defaults(func=_export)

    for command in ev_sub.choices.values():
        command.set_defaults(func=_command(command.get_default("func")))
