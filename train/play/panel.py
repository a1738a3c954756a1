"""The page of ``csd play``'s viser viewer: the controls whose values make the :class:`Controls` of the next step,
the live plots, the speed of the simulation, and the words in the scene (a title, each world's skill).

The simulation thread reads the widgets' values between steps (:meth:`Panel.controls`) and writes everything
else, so the viser threads that update the widgets never touch the worlds.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from train.play.session import PLOTS, Controls, Player, Telemetry

if TYPE_CHECKING:
    import viser

MODES = {"one skill for every world": "skill", "a spread of skills": "spread", "walk to a goal": "goal"}
"""The page's names of the modes."""
CONTROLS_ORDER, PLOTS_ORDER = -2.0, -1.0
"""Where csd's folders sit in the panel: before Newton's (Simulation at 0, Visualization at 10)."""
PLOT_SECONDS = 10.0
"""[s] of simulated time a live plot shows."""
PLOT_HEIGHT = 110
"""[px] of each live plot, so that three of them and the controls fit a laptop's screen."""
PLOT_COLORS = ("#3b82f6", "#16a34a", "#ea580c")
TITLE_HEIGHT, WORLD_LABEL_HEIGHT = 2.5, 0.5
"""[m] above the ground of the title (over the middle of the worlds) and above each base of its skill's label."""


def _degrees(angle: float) -> float:
    """``angle`` [deg] in the sliders' range, -180 to 180."""
    return (float(angle) + 180.0) % 360.0 - 180.0


def describe_controls(player: Player, c: Controls) -> str:
    """What the worlds are asked to do, in words."""
    if c.mode == "goal":
        yaw = f", yaw {_degrees(c.goal[2]):.0f}°" if player.has_heading and len(c.goal) == 3 else ""
        return f"walking to the goal ({c.goal[0]:.1f}, {c.goal[1]:.1f}) m{yaw}"
    if c.mode == "spread":
        return "a spread of skills" + ("" if player.prior.discrete else f" from {_degrees(c.direction_deg):.0f}°")
    if player.prior.discrete:
        return f"skill {c.skill_index % player.prior.width} in every world"
    length = "" if player.prior.distribution == "sphere" else f", ‖z‖ {c.magnitude:.2f} R"
    heading = f", heading {c.heading:.2f}" if player.prior.width == 3 else ""
    return f"skill {_degrees(c.direction_deg):.0f}°{length}{heading} in every world"


def speed_text(steps_per_second: float | None, dt: float) -> str:
    """The simulation's rate of policy steps of ``dt`` [s] (``None``: paused) against real time, in words."""
    if steps_per_second is None:
        return "paused"
    return f"**{steps_per_second:.1f} steps/s**, {steps_per_second * dt:.2f}× real time"


def world_skills(player: Player, c: Controls) -> list[str]:
    """The skill of each world in spread mode, in words."""
    n, prior = player.env.num_envs, player.prior
    if prior.discrete:
        return [f"skill {i % prior.width}" for i in range(n)]
    return [f"skill {_degrees(c.direction_deg + 360.0 * i / n):.0f}°" for i in range(n)]


class Panel:
    """The controls folder of a viser server for ``player``'s run, starting at ``controls``, and the plots below
    it; ``about`` names the policy.

    Attributes (viser GUI handles; assigning ``.value`` is what a user's edit in the page does):
        mode: dropdown of :data:`MODES`' names (the goal only for runs with a latent space).
        direction, magnitude, heading: sliders of the continuous skill (heading: 3-D skills only).
        skill_index: slider of the discrete skill.
        goal_x, goal_y, goal_yaw: the goal [m], [m], [deg] (yaw: 3-D skills with a heading only).
        speed: how fast the worlds run against real time.
        plots: :class:`LivePlots`.

    Only the controls of the chosen mode are shown: the skill's outside goal mode, the goal's in it.
    """

    def __init__(self, server: viser.ViserServer, player: Player, controls: Controls, about: str) -> None:
        gui, prior = server.gui, player.prior
        names = [n for n, m in MODES.items() if m != "goal" or player.goal_controller is not None]
        self.direction = self.magnitude = self.heading = self.skill_index = None
        self.goal_x = self.goal_y = self.goal_yaw = None
        with gui.add_folder("Skills", order=CONTROLS_ORDER):
            gui.add_markdown(f"**{about}**")
            self.speed = gui.add_markdown("starting …")
            start = next(n for n in names if MODES[n] == controls.mode)
            self.mode = gui.add_dropdown("mode", names, initial_value=start)
            if prior.discrete:
                self.skill_index = gui.add_slider("skill", 0, prior.width - 1, 1, controls.skill_index % prior.width)
            else:
                self.direction = gui.add_slider("direction [deg]", -180.0, 180.0, 1.0, _degrees(controls.direction_deg),
                                                hint="where z points in the latent plane: the way the robots walk")
                if prior.distribution != "sphere":
                    self.magnitude = gui.add_slider("magnitude", 0.0, 1.0, 0.01, controls.magnitude,
                                                    hint=f"‖z‖ as a fraction of the skill radius {prior.radius:g}")
                if prior.width == 3:
                    self.heading = gui.add_slider("heading", -1.0, 1.0, 0.01, controls.heading,
                                                  hint="the third latent component, as a fraction of ‖z‖")
            if player.goal_controller is not None:
                g = controls.goal
                self.goal_x = gui.add_number("goal x [m]", float(g[0]), step=0.1, hint="from each world's spawn")
                self.goal_y = gui.add_number("goal y [m]", float(g[1]), step=0.1, hint="from each world's spawn")
                if player.has_heading:
                    yaw = _degrees(g[2]) if len(g) == 3 else 0.0
                    self.goal_yaw = gui.add_slider("goal yaw [deg]", -180.0, 180.0, 1.0, yaw)
        self.plots = LivePlots(gui, player.run.dt)
        self._skill = [h for h in (self.direction, self.magnitude, self.heading, self.skill_index) if h is not None]
        self._goal = [h for h in (self.goal_x, self.goal_y, self.goal_yaw) if h is not None]
        self.mode.on_update(lambda _: self._show())
        self._show()

    def _show(self) -> None:
        goal = MODES[self.mode.value] == "goal"
        for h in self._skill:
            h.visible = not goal
        for h in self._goal:
            h.visible = goal

    def controls(self) -> Controls:
        """The controls the page shows now."""

        def value(handle, default):
            return default if handle is None else handle.value

        goal = (float(self.goal_x.value), float(self.goal_y.value)) if self.goal_x is not None else (0.0, 0.0)
        return Controls(mode=MODES[self.mode.value], direction_deg=float(value(self.direction, 0.0)),
                        magnitude=float(value(self.magnitude, 1.0)), heading=float(value(self.heading, 0.0)),
                        skill_index=int(value(self.skill_index, 0)),
                        goal=goal + ((float(self.goal_yaw.value),) if self.goal_yaw is not None else ()))

    def show_speed(self, steps_per_second: float | None, dt: float) -> None:
        self.speed.content = speed_text(steps_per_second, dt)


class LivePlots:
    """One uPlot chart per entry of :data:`PLOTS` over the last :data:`PLOT_SECONDS` of simulated time (x: the
    sim time [s]). Only finite values are plotted; a field that is ``None`` (the goal distance outside goal mode)
    empties and hides its chart. A chart is made at its first value and never sent empty data: viser's client
    cannot range an empty series and would not draw that chart again."""

    def __init__(self, gui, dt: float) -> None:
        self.gui = gui
        # The x axis named in the folder's title: an axis label would cost each chart a fifth of its height.
        self.folder = gui.add_folder("Plots (x: sim time [s])", order=PLOTS_ORDER)
        self.samples = {name: deque(maxlen=max(2, round(PLOT_SECONDS / dt))) for name in PLOTS}
        self.charts: dict[str, object] = {}

    def add(self, time: float, stepped: Telemetry) -> None:
        """The values of the step that ended at sim time ``time`` [s]."""
        for order, (name, field) in enumerate(PLOTS.items()):
            value, samples, chart = getattr(stepped, field), self.samples[name], self.charts.get(name)
            if value is None:
                samples.clear()
                if chart is not None:
                    chart.visible = False
                continue
            if not math.isfinite(value):
                continue
            samples.append((time, value))
            data = tuple(np.array(samples, dtype=np.float64).T)
            if chart is None:
                self.charts[name] = self._chart(name, data, order)
            else:
                chart.data = data
                chart.visible = True

    def _chart(self, name: str, data: tuple[np.ndarray, np.ndarray], order: int):
        from viser import uplot

        with self.folder:
            return self.gui.add_uplot(
                data, (uplot.Series(label="sim time [s]"),
                       uplot.Series(label=name, stroke=PLOT_COLORS[order % len(PLOT_COLORS)], width=2)),
                scales={"x": uplot.Scale(time=False)}, legend=uplot.Legend(live=False), height=PLOT_HEIGHT,
                order=float(order))


class SceneLabels:
    """Words in the scene, which a recording keeps: a title over the middle of the worlds (drawn at ``offsets``
    (N, 3)) naming the policy and what the worlds are asked to do, and in spread mode each world's skill over
    its robot."""

    def __init__(self, server: viser.ViserServer, offsets: np.ndarray) -> None:
        self.offsets = offsets
        middle = offsets.mean(axis=0) + np.array([0.0, 0.0, TITLE_HEIGHT])
        self.title = server.scene.add_label("/csd/title", "", position=tuple(middle), anchor="bottom-center",
                                            font_screen_scale=1.3)
        self.worlds = [server.scene.add_label(f"/csd/skill/{i}", "", position=tuple(o), anchor="bottom-center",
                                              visible=False) for i, o in enumerate(offsets)]

    def draw(self, title: str, skills: list[str] | None, base: np.ndarray) -> None:
        """``title``; ``skills``: each world's in words, or ``None`` to show none; ``base`` (N, 3): where the
        bases are [m], each in its world."""
        if self.title.text != title:
            self.title.text = title
        for i, label in enumerate(self.worlds):
            if label.visible != (skills is not None):
                label.visible = skills is not None
            if skills is not None:
                if label.text != skills[i]:
                    label.text = skills[i]
                label.position = tuple(self.offsets[i] + base[i] + np.array([0.0, 0.0, WORLD_LABEL_HEIGHT]))
