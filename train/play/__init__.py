"""``csd play``: a few worlds of a trained policy in one of Newton's viewers, in real time, steered from the
browser page of the viser viewer (:mod:`train.play.panel`) or by the flags that start it.

:func:`play` runs until the viewer closes, ``--steps`` are done, or SIGINT/SIGTERM, which stop the server,
write the recording so far and leave with the shell's 128 + signal, as ``csd train`` does.
"""

from __future__ import annotations

import time

from csd.config.play import PlayConfig
from train.play.panel import Panel, SceneLabels, describe_controls, world_skills
from train.play.session import PLOTS, Controls, Player, Telemetry, open_policy
from train.play.viewers import (GoalMarkers, Trails, check_viewer, fold_display_options, frame_worlds, make_viewer,
                                suit_legged_robots, world_offsets)
from train.signals import StopSignals, Stopped

__all__ = ["Controls", "Panel", "Player", "Session", "Telemetry", "play"]

PAUSED_POLL = 0.02
"""[s] how often a paused viewer looks for the page's input."""
SPEED_EVERY = 1.0
"""[s] of wall time over which the page's speed is measured."""


def describe(player: Player) -> str:
    """The policy: its robot, method, skills and checkpoint."""
    run, c = player.run, player.run.config
    what = f"{c.objective.method} {player.prior.width}-{'skill' if player.prior.discrete else 'D'}"
    return (f"{c.env.scene.robot}, {what}, "
            f"{'untrained' if run.path is None else f'{run.path.name}, iteration {run.iteration}'}")


class Session:
    """A :class:`Player` in a started viewer (a viser server answers at :attr:`url`): each base's trail, the goal
    markers, and in the browser the page's controls, live plots and speed, and the scene's labels."""

    def __init__(self, cfg: PlayConfig) -> None:
        check_viewer(cfg)
        run, objective = open_policy(cfg)
        self.cfg, self.scene = cfg, run.env.scene
        self.player = Player(run, objective, Controls.of(cfg))
        self.viewer = make_viewer(cfg, fps=max(1, round(1.0 / run.dt)))
        try:
            self.viewer.set_model(self.scene.model)
            suit_legged_robots(self.viewer)
            self.viewer.set_world_offsets((cfg.spacing, cfg.spacing, 0.0))
            offsets = world_offsets(self.viewer, run.env.num_envs)
            self.trails = Trails(self.viewer, offsets, run.dt, self.player.base_positions())
            self.goals = GoalMarkers(self.viewer, offsets)
            frame_worlds(self.viewer, offsets)
            self.panel = self.labels = None
            if cfg.viewer == "viser":
                fold_display_options(self.viewer)
                self.panel = Panel(self.viewer.server, self.player, self.player.controls, describe(self.player))
                self.labels = SceneLabels(self.viewer.server, offsets)
            if cfg.viewer in ("viser", "gl"):
                self.viewer.set_reset_callback(self.reset)
        except BaseException:
            self.viewer.close()
            raise

    @property
    def url(self) -> str | None:
        """The page of a viser viewer."""
        return self.viewer.url if self.cfg.viewer == "viser" else None

    def reset(self) -> None:
        """Every world back to its spawn, where its trail starts anew (the viewer's Reset)."""
        self.player.reset()
        self.trails.restart(self.player.base_positions())

    def frame(self, stepped: Telemetry | None) -> None:
        """Draw the worlds as they are; ``stepped``: the step just taken, for the trails and plots."""
        p = self.player
        self.viewer.begin_frame(p.time)  # runs the page's Reset, if clicked
        base = p.base_positions()
        if stepped is not None:
            self.trails.step(base, stepped.restarted)
        self.viewer.log_state(self.scene.state)
        self.trails.draw()
        self.goals.draw(p.goal().cpu().numpy() if p.controls.mode == "goal" else None, base)
        if self.labels is not None:
            self.labels.draw(f"{describe(p)} · {describe_controls(p, p.controls)}",
                             world_skills(p, p.controls) if p.controls.mode == "spread" else None, base)
        if stepped is not None:
            if self.panel is not None:
                self.panel.plots.add(p.time, stepped)
            else:
                for name, field in PLOTS.items():
                    value = getattr(stepped, field)
                    if value is not None:
                        self.viewer.log_scalar(name, value)
        self.viewer.end_frame()

    def run(self, signals: StopSignals) -> int:
        """Step and draw until the viewer closes, ``--steps`` are done or a signal arrives; the steps taken."""
        cfg, p, live = self.cfg, self.player, self.cfg.viewer in ("viser", "gl")
        self.frame(None)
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
            if self.cfg.viewer == "viser" and self.cfg.record:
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
    print(f"csd play: {describe(session.player)}: {steps} steps")
    if cfg.record:
        print(f"wrote {cfg.record} ({steps} steps)")
    if signals.signum is not None:
        raise Stopped(signals.signum)
