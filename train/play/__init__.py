"""``csd play``: a few worlds of a trained policy in one of Newton's viewers, in real time, steered from the
browser page of the viser viewer (:mod:`train.play.panel`) or by the flags that start it.

:func:`play` runs until the viewer closes, ``--steps`` are done, or SIGINT/SIGTERM, which stop the server,
write the recording so far and leave with the shell's 128 + signal, as ``csd train`` does.
"""

from __future__ import annotations

import time

from csd.config.play import PlayConfig
from train.play.panel import Panel
from train.play.session import Controls, Player, Telemetry, open_policy
from train.play.viewers import GoalMarkers, check_viewer, frame_worlds, make_viewer
from train.signals import StopSignals, Stopped

__all__ = ["Controls", "Panel", "Player", "Session", "Telemetry", "play"]

PAUSED_POLL = 0.02
"""[s] how often a paused viewer looks for the page's input."""
PLOTS = {"base speed [m/s]": "speed", "r_int": "intrinsic_reward", "distance to goal [m]": "goal_distance"}
"""The viewer's live plots and the :class:`Telemetry` field each shows."""


def describe(player: Player) -> str:
    run, c = player.run, player.run.config
    what = f"{c.objective.method} {player.prior.width}-{'skill' if player.prior.discrete else 'D'}"
    return f"**{what}**, {'untrained' if run.path is None else f'{run.path.name}, iteration {run.iteration}'}"


class Session:
    """A :class:`Player` in a started viewer (a viser server answers at :attr:`url`): the page's controls, the
    goal markers, the live plots."""

    def __init__(self, cfg: PlayConfig) -> None:
        check_viewer(cfg)
        run, objective = open_policy(cfg)
        self.cfg, self.scene = cfg, run.env.scene
        self.player = Player(run, objective, Controls.of(cfg))
        self.viewer = make_viewer(cfg, fps=max(1, round(1.0 / run.dt)))
        try:
            self.viewer.set_model(self.scene.model)
            self.viewer.set_world_offsets((cfg.spacing, cfg.spacing, 0.0))
            self.goals = GoalMarkers(self.viewer, run.env.num_envs)
            frame_worlds(self.viewer, self.goals.offsets)
            self.panel = None
            if cfg.viewer == "viser":
                self.panel = Panel(self.viewer.server, self.player, self.player.controls, describe(self.player))
                self.viewer.set_reset_callback(self.player.reset)
        except BaseException:
            self.viewer.close()
            raise

    @property
    def url(self) -> str | None:
        """The page of a viser viewer."""
        return self.viewer.url if self.cfg.viewer == "viser" else None

    def frame(self, stepped: Telemetry | None) -> None:
        """Draw the worlds as they are; ``stepped``: the step just taken, for the plots."""
        p = self.player
        self.viewer.begin_frame(p.time)
        self.viewer.log_state(self.scene.state)
        self.goals.draw(p.goal().cpu().numpy() if p.controls.mode == "goal" else None)
        if stepped is not None:
            for name, field in PLOTS.items():
                self.viewer.log_scalar(name, getattr(stepped, field))
        self.viewer.end_frame()

    def run(self, signals: StopSignals) -> int:
        """Step and draw until the viewer closes, ``--steps`` are done or a signal arrives; the steps taken."""
        cfg, p, live = self.cfg, self.player, self.cfg.viewer in ("viser", "gl")
        self.frame(None)
        due = time.monotonic()
        while self.viewer.is_running() and signals.signum is None and (cfg.steps == 0 or p.steps < cfg.steps):
            if self.panel is not None:
                p.controls = self.panel.controls()
            stepped = p.step() if self.viewer.should_step() else None
            self.frame(stepped)
            if live:  # real time: one policy step per dt of the wall clock; a slow step is not made up in a burst
                now = time.monotonic()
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
    if cfg.record:
        print(f"wrote {cfg.record} ({steps} steps)")
    if signals.signum is not None:
        raise Stopped(signals.signum)
