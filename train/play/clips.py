"""Clips of a policy while it trains (``csd train --video-interval K``): after every K-th iteration, a spread of
skills (:class:`train.play.Player`'s ``spread`` mode) with the current policy in worlds of its own, filmed as
``csd play --video`` films (:meth:`train.play.Session.film`) into the run directory's
``videos/iteration_<k>.mp4`` and added to TensorBoard (:data:`train.run_dir.VIDEO_TAG`).

The clip's worlds are not the training worlds, its networks run in eval mode (no spectral-norm power step) and
torch's random streams are restored after it, so a clip changes nothing of the training that follows.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch

from csd.config import PlayConfig, TrainConfig
from csd.env.registry import build_env
from train import run_dir as rd
from train.evaluation.loading import LoadedRun
from train.play import Controls, Player, Session
from train.play.video import check_video
from train.skill_runner import SkillRunner

MOVIEPY_INSTALL = "pip install 'moviepy<2' (in a csd checkout: pip install -e '.[viewer]')"
"""What installs the package torch's ``SummaryWriter.add_video`` encodes with (its ``moviepy.editor``, gone in 2.0)."""
FLAG = "--video-interval"


class TrainingClips:
    """The clips of ``runner``'s run (``cfg``: its resolved config) into ``run_dir``; built before the first
    iteration, so that a machine that cannot film says so before any training."""

    def __init__(self, runner: SkillRunner, cfg: TrainConfig, run_dir: Path) -> None:
        env = runner.env
        if env.scene is None:
            raise ValueError(f"{FLAG}: clips show the Newton scene of the ANYmal env; this run's env is {env.kind}")
        try:
            import moviepy.editor  # noqa: F401
        except ImportError as e:
            raise ValueError(f"{FLAG}: TensorBoard's clips need moviepy 1: {MOVIEPY_INSTALL}") from e
        check_video(rd.clip(run_dir, 0), FLAG)
        self.runner, self.cfg, self.run_dir = runner, cfg, run_dir
        clip_cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, num_envs=cfg.video_envs))
        device = str(env.device)
        clip_env = build_env(clip_cfg, device, runner.alg.skill_prior.width, env.kind, env.settings())
        self.run = LoadedRun(run_dir, clip_cfg, clip_env, runner.alg.get_policy(), runner.alg.encoder,
                             runner.alg.objective, device, 0)
        player = Player(self.run, Controls(mode="spread"))
        self.session = Session(PlayConfig(video=str(rd.clip(run_dir, 0)), num_envs=cfg.video_envs, device=device,
                                          mode="spread"), player)
        self._devices = [torch.device(device).index or 0] if torch.device(device).type == "cuda" else []

    def after(self, iteration: int, writer) -> None:
        """The clip after ``iteration`` completed iterations, when it is a multiple of the interval (``writer``: the
        run's TensorBoard ``SummaryWriter``, or ``None``)."""
        if iteration % self.cfg.video_interval:
            return
        run = self.run
        run.iteration = iteration
        path = rd.clip(self.run_dir, iteration)
        modes = [(net, net.training) for net in (run.actor, run.encoder)]
        try:
            for net, _ in modes:
                net.eval()
            with torch.random.fork_rng(devices=self._devices):
                self.session.reset()
                frames = self.session.film(path, self.cfg.video_length, keep=writer is not None, progress=False)
        finally:
            for net, training in modes:
                net.train(training)
        if writer is not None:
            # At half the size (pixels averaged in 2 × 2): TensorBoard keeps an animated GIF of every clip in its
            # event file, a quarter as large so.
            t, h, w, c = np.shape(frames)
            small = np.stack(frames)[:, :h // 2 * 2, :w // 2 * 2].reshape(t, h // 2, 2, w // 2, 2, c).mean(axis=(2, 4))
            video = torch.from_numpy(small.round().astype(np.uint8)).permute(0, 3, 1, 2)[None]  # (1, T, C, H, W)
            writer.add_video(rd.VIDEO_TAG, video, iteration, fps=round(1.0 / run.dt))

    def close(self) -> None:
        self.session.close()
