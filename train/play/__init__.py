"""``csd play``: a few worlds of a trained policy in one of Newton's viewers, in real time, steered from the
browser page of the viser viewer (:mod:`train.play.panel`) or by the flags that start it; or, with ``--video``,
rendered headless into a video file (:mod:`train.play.video`).

:func:`play` runs until the viewer closes, ``--steps`` are done, or SIGINT/SIGTERM, which stop the server,
write the recording (or video) so far and leave with the shell's 128 + signal, as ``csd train`` does.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from csd.config.play import VIDEO_STEPS, PlayConfig
from train.play.panel import Panel, SceneLabels, describe_controls, world_skills
from train.play.session import PLOTS, Controls, Player, Telemetry, describe_policy, open_policy
from train.play.viewers import (FollowCamera, GoalMarkers, Trails, check_viewer, fold_display_options, frame_worlds,
                                make_viewer, show_worlds)
from train.signals import StopSignals, Stopped

__all__ = ["Controls", "Panel", "Player", "Session", "Telemetry", "play"]

PAUSED_POLL = 0.02
"""[s] how often a paused viewer looks for the page's input."""
SPEED_EVERY = 1.0
"""[s] of wall time over which the page's speed is measured."""


class Session:
    """A :class:`Player` in a started viewer (a viser server answers at :attr:`url`): each base's trail, the goal
    markers, and in the browser the page's controls, live plots and speed, and the scene's labels; with
    ``cfg.video``, a headless one whose camera follows the worlds and whose frames :meth:`film` writes.

    ``player``: the worlds and policy to show (default: ``cfg``'s, :func:`open_policy`)."""

    def __init__(self, cfg: PlayConfig, player: Player | None = None) -> None:
        check_viewer(cfg)
        if player is None:
            player = Player(open_policy(cfg), Controls.of(cfg))
        run = player.run
        self.cfg, self.env, self.player = cfg, run.env, player
        self.kind = "video" if cfg.video else cfg.viewer
        """The viewer: ``cfg.viewer``'s, or ``video``: the headless one of ``--video``."""
        self.viewer = make_viewer(cfg, fps=max(1, round(1.0 / run.dt)))
        self.caption = [describe_policy(run)]
        """What the worlds show, in words: the policy, then what they are asked to do (the title of the page)."""
        try:
            offsets = show_worlds(self.viewer, self.env, cfg.spacing)
            self.trails = Trails(self.viewer, offsets, run.dt, self.player.base_positions())
            self.goals = GoalMarkers(self.viewer, offsets)
            frame_worlds(self.viewer, offsets)
            self.panel = self.labels = self.camera = None
            if self.kind == "video":
                self.camera = FollowCamera(self.viewer, offsets, run.dt, self.player.base_positions())
            elif self.kind == "viser":
                fold_display_options(self.viewer)
                self.panel = Panel(self.viewer.server, player, player.controls, describe_policy(run))
                self.labels = SceneLabels(self.viewer.server, offsets)
            if self.kind in ("viser", "gl"):
                self.viewer.set_reset_callback(self.reset)
        except BaseException:
            self.viewer.close()
            raise

    @property
    def url(self) -> str | None:
        """The page of a viser viewer."""
        return self.viewer.url if self.kind == "viser" else None

    def reset(self) -> None:
        """Every world back to its spawn, where its trail starts anew (the viewer's Reset) and the camera looks."""
        self.player.reset()
        self.trails.restart(self.player.base_positions())
        if self.camera is not None:
            self.camera.snap(self.player.base_positions())

    def frame(self, stepped: Telemetry | None) -> None:
        """Draw the worlds as they are; ``stepped``: the step just taken, for the trails and plots."""
        p = self.player
        self.viewer.begin_frame(p.time)  # runs the page's Reset, if clicked
        base = p.base_positions()
        if stepped is not None:
            self.trails.step(base, stepped.restarted)
        self.env.record_frame(self.viewer)
        self.trails.draw()
        goal = p.goal().cpu().numpy() if p.controls.mode == "goal" else None
        self.goals.draw(goal, base)
        self.caption = [describe_policy(p.run), describe_controls(p, p.controls)]
        if self.labels is not None:
            self.labels.draw(" · ".join(self.caption),
                             world_skills(p, p.controls) if p.controls.mode == "spread" else None, base)
        if self.camera is not None:
            self.camera.follow(base, goal)
        if stepped is not None:
            if self.panel is not None:
                self.panel.plots.add(p.time, stepped)
            else:
                for name, field in PLOTS.items():
                    value = getattr(stepped, field)
                    if value is not None:
                        self.viewer.log_scalar(name, value)
        self.viewer.end_frame()

    def capture(self) -> np.ndarray:
        """The frame the headless viewer drew last, with :attr:`caption` written into it, (H, W, 3) uint8."""
        from train.play.video import draw_caption

        return draw_caption(self.viewer.get_frame().numpy(), self.caption)

    def film(self, path: str | Path, steps: int, signals: StopSignals | None = None, keep: bool = False,
             progress: bool = True) -> list[np.ndarray]:
        """``steps`` policy steps (fewer if a signal arrives) from where the worlds are, one frame each into the
        video ``path``, which plays at 1 / dt frames per second: in real time. The frames when ``keep``."""
        from train.play.video import VideoWriter

        p, kept = self.player, []
        writer = VideoWriter(path, self.cfg.width, self.cfg.height, 1.0 / p.run.dt)
        try:
            with tqdm(total=steps, desc=Path(path).name, unit="step", dynamic_ncols=True, disable=not progress,
                      leave=False) as bar:
                for _ in range(steps):
                    if signals is not None and signals.signum is not None:
                        break
                    self.frame(p.step())
                    frame = self.capture()
                    writer.write(frame)
                    if keep:
                        kept.append(frame)
                    bar.update()
        finally:
            writer.close()
        return kept

    def run(self, signals: StopSignals) -> int:
        """Step and draw until the viewer closes, ``--steps`` are done or a signal arrives; the steps taken."""
        cfg, p, live = self.cfg, self.player, self.kind in ("viser", "gl")
        self.frame(None)
        if self.kind == "video":
            self.film(cfg.video, cfg.steps or VIDEO_STEPS, signals)
            return p.steps
        due = since = time.monotonic()
        counted = 0
        while self.viewer.is_running() and signals.signum is None and (cfg.steps == 0 or p.steps < cfg.steps):
            if self.panel is not None:
                p.controls = self.panel.controls()
            stepped = p.step() if self.viewer.should_step() else None
            self.frame(stepped)
            counted += stepped is not None
            now = time.monotonic()
            if self.panel is not None and now - since >= SPEED_EVERY:
                self.panel.show_speed(None if self.viewer.is_paused() else counted / (now - since), p.run.dt)
                counted, since = 0, now
            if live:  # real time: one policy step per dt of the wall clock; a slow step is not made up in a burst
                due = max(due + (p.run.dt if stepped is not None else PAUSED_POLL), now)
                time.sleep(due - now)
        return p.steps

    def close(self) -> None:
        """Stop the viewer; a recording is written (an error writing it is raised, not swallowed)."""
        try:
            if self.kind == "viser" and self.cfg.record:
                self.viewer.save_recording()  # close() would swallow an error writing it
        finally:
            self.viewer.close()


def play(cfg: PlayConfig) -> None:
    """``csd play``: serve, say where, run, and stop (:class:`train.signals.Stopped` after SIGINT/SIGTERM)."""
    signals = StopSignals()
    session = Session(cfg)
    try:
        if session.url:
            print(f"csd play: open {session.url} (Ctrl-C stops)", flush=True)
        signals.install()
        steps = session.run(signals)
    finally:
        signals.restore()
        session.close()
    print(f"csd play: {describe_policy(session.player.run)}: {steps} steps")
    if cfg.record or cfg.video:
        print(f"wrote {cfg.record or cfg.video} ({steps} steps)")
    if signals.signum is not None:
        raise Stopped(signals.signum)
