"""Rollouts of a loaded run: episodes with skills set from outside, what the states hold, the results files."""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from csd.goal import yaw_of_quat
from train.evaluation.loading import LoadedRun

SkillFn = Callable[[int, torch.Tensor], torch.Tensor | None]
"""``fn(step, state)`` → the skills (N, d) to use from this step on, or ``None`` to keep the current ones."""


class UsdRecorder:
    """Time-sampled USD of the env's Newton scene through ``newton.viewer.ViewerUSD``, one frame per policy step."""

    def __init__(self, path: str | Path, run: LoadedRun) -> None:
        if run.env.scene is None:
            raise ValueError(f"--record {path}: recording needs the Newton scene (the ANYmal env); "
                             f"{run.path} is a {run.env.kind} run")
        from newton.viewer import ViewerUSD

        self.path = Path(path)
        self.env = run.env
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.viewer = ViewerUSD(str(path), fps=max(1, round(1.0 / run.dt)), num_frames=None)
            self.env.record_to(self.viewer)
        except Exception as e:
            raise ValueError(f"--record {path}: cannot write the USD file: {e}") from e

    def frame(self, time: float) -> None:
        self.viewer.begin_frame(time)
        self.env.record_frame(self.viewer)
        self.viewer.end_frame()

    def close(self) -> None:
        self.viewer.close()


class VideoRecorder:
    """The rollout rendered headless into a video (``csd play --video``'s: :mod:`train.play.video`), one frame per
    policy step at 1 / dt fps, the camera following the worlds, ``caption`` written into every frame and, while
    :attr:`goals` is set, each world's goal drawn as ``csd play`` draws it."""

    def __init__(self, path: str | Path, run: LoadedRun, caption: list[str]) -> None:
        from csd.config import PlayConfig
        from train.play.video import VideoWriter, headless_viewer
        from train.play.viewers import FollowCamera, GoalMarkers, show_worlds

        if run.env.scene is None:
            raise ValueError(f"--video {path}: a video shows the Newton scene (the ANYmal env); "
                             f"{run.path} is a {run.env.kind} run")
        look = PlayConfig()  # csd play's spacing and frame size
        self.run, self.caption, self.path = run, caption, Path(path)
        self.goals: Callable[[], np.ndarray] | None = None
        """Each world's goal now, (N, 2 | 3): x, y [m] (and yaw [rad]); ``None`` draws none."""
        self.viewer = headless_viewer(look.width, look.height, "--video")
        try:
            offsets = show_worlds(self.viewer, run.env, look.spacing)
            self.markers = GoalMarkers(self.viewer, offsets)
            self.camera = FollowCamera(self.viewer, offsets, run.dt, self.run.base_positions())
            self.writer = VideoWriter(self.path, look.width, look.height, 1.0 / run.dt)
        except BaseException:
            self.viewer.close()
            raise

    def frame(self, time: float) -> None:
        from train.play.video import draw_caption

        base, goal = self.run.base_positions(), None if self.goals is None else self.goals()
        self.viewer.begin_frame(time)
        self.run.env.record_frame(self.viewer)
        self.markers.draw(goal, base)
        self.camera.follow(base, goal)
        self.viewer.end_frame()
        self.writer.write(draw_caption(self.viewer.get_frame().numpy(), self.caption))

    def close(self) -> None:
        try:
            self.writer.close()
        finally:
            self.viewer.close()


Recorder = UsdRecorder | VideoRecorder
"""What records a rollout, one frame per policy step (``frame(time)``, ``close()``)."""


@contextlib.contextmanager
def recording(path: str | None, run: LoadedRun, caption: list[str] | None = None
              ) -> Iterator[Recorder | None]:
    """A recorder to ``path`` for the block (none without a path), closed and announced after it: a
    :class:`VideoRecorder` with ``caption`` for a video file, else a :class:`UsdRecorder`."""
    from csd.config.play import VIDEO_SUFFIXES

    if not path:
        recorder = None
    elif Path(path).suffix.lower() in VIDEO_SUFFIXES:
        recorder = VideoRecorder(path, run, caption or [])
    else:
        recorder = UsdRecorder(path, run)
    try:
        yield recorder
    finally:
        if recorder is not None:
            recorder.close()
            print(f"wrote {recorder.path}")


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


def progress(desc: str, batches: int, steps: int, worlds: int) -> tqdm:
    """The progress bar (on stderr) of ``batches`` rollouts of ``steps`` steps in ``worlds`` worlds."""
    return tqdm(total=batches * steps, desc=f"{desc}: {batches} batch{'es' if batches > 1 else ''} of {worlds} worlds",
                unit="step", dynamic_ncols=True)


def rollout(run: LoadedRun, steps: int, skill_fn: SkillFn, recorder: Recorder | None = None,
            bar: tqdm | None = None, batch: int = 0) -> Rollout:
    """One episode of ``steps`` policy steps in every world from a fresh reset, spawned from draw 1 + ``batch``
    (:meth:`csd.env.contract.SkillEnv.rewind`) whatever ran in the env before; ``skill_fn`` sets the skills; ``bar``
    advances by one per step."""
    env, N = run.env, run.env.num_envs
    with torch.inference_mode():
        env.rewind(1 + batch)
        obs = env.get_observations()
        states, skills, valid = [obs["state"].clone()], [], [torch.ones(N, dtype=torch.bool, device=run.device)]
        alive = torch.ones(N, dtype=torch.bool, device=run.device)
        fell = torch.zeros(N, dtype=torch.bool, device=run.device)
        if recorder is not None:
            recorder.frame(0.0)
        for t in range(steps):
            z = skill_fn(t, obs["state"])
            if z is not None:
                obs = env.set_skills(z)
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


def padded(rows: np.ndarray | torch.Tensor, count: int) -> np.ndarray | torch.Tensor:
    """``rows`` (M ≤ count, …) filled up to ``count`` rows with its first rows (a batch of every world)."""
    if len(rows) == count:
        return rows
    fill = rows[np.arange(count - len(rows)) % len(rows)]
    return torch.cat((rows, fill)) if isinstance(rows, torch.Tensor) else np.concatenate((rows, fill))


def rollout_skills(run: LoadedRun, skills: torch.Tensor, steps: int, recorder: Recorder | None = None,
                   desc: str = "rollouts") -> Rollout:
    """Episodes with fixed skills (M, d), in batches of the env's worlds (the last batch is padded), under a
    progress bar named ``desc``."""
    N, parts = run.env.num_envs, []
    starts = range(0, skills.shape[0], N)
    with progress(desc, len(starts), steps, N) as bar:
        for start in starts:
            chunk = skills[start:start + N]
            z = padded(chunk, N).to(run.device)
            parts.append(rollout(run, steps, lambda t, state, z=z: z if t == 0 else None,
                                 recorder if start == 0 else None, bar, start // N).select(chunk.shape[0]))
    return Rollout.concat(parts)


def _columns(states: np.ndarray, s: slice | tuple[int, int]) -> np.ndarray:
    a, b = (s.start, s.stop) if isinstance(s, slice) else s
    return states[..., a:b]


def base_xy(run: LoadedRun, states: np.ndarray) -> np.ndarray:
    """(…, 2) [m] base x, y (world-origin frame) of raw states."""
    p0, _ = run.position_columns
    return states[..., p0:p0 + 2]


def base_velocity(run: LoadedRun, r: Rollout) -> np.ndarray:
    """(N, T + 1, k) [m/s]: the base's linear velocity as the state holds it (``SkillEnv.base_velocity``: the ANYmal's,
    in its base frame), else the position's finite differences."""
    if run.env.base_velocity is not None:
        return _columns(r.states, run.env.base_velocity)
    p = _columns(r.states, run.position_columns)
    v = np.zeros_like(p)
    v[:, 1:] = (p[:, 1:] - p[:, :-1]) / r.dt
    return v


def base_yaw(run: LoadedRun, states: np.ndarray) -> np.ndarray | None:
    """(…,) [rad] base yaw of raw states, ``None`` for an env without a heading."""
    q = run.quat_columns
    return None if q is None else yaw_of_quat(torch.from_numpy(_columns(states, q)).double()).numpy()


def latents(run: LoadedRun, states: np.ndarray, batch: int = 65536) -> np.ndarray:
    """φ of raw states (…, S) → (…, d), evaluated on the run's device in batches."""
    flat = states.reshape(-1, states.shape[-1])
    out = []
    with torch.inference_mode():
        for i in range(0, flat.shape[0], batch):
            out.append(run.encoder(torch.from_numpy(flat[i:i + batch]).to(run.device)).float().cpu().numpy())
    return np.concatenate(out).reshape(*states.shape[:-1], -1)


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
