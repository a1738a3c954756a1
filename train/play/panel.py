"""The page's controls of ``csd play``: viser widgets whose values make the :class:`Controls` of the next step.

The simulation thread reads the widgets' values between steps (:meth:`Panel.controls`), so the viser
threads that update them never touch the worlds.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from train.play.session import Controls, Player

if TYPE_CHECKING:
    import viser

MODES = {"one skill for every world": "skill", "a spread of skills": "spread", "walk to a goal": "goal"}
"""The page's names of the modes."""


def _degrees(angle: float) -> float:
    """``angle`` [deg] in the sliders' range, -180 to 180."""
    return (float(angle) + 180.0) % 360.0 - 180.0


class Panel:
    """The controls folder of a viser server for ``player``'s run, starting at ``controls``.

    Attributes (viser GUI handles; assigning ``.value`` is what a user's edit in the page does):
        mode: dropdown of :data:`MODES`' names (the goal only for runs with a latent space).
        direction, magnitude, heading: sliders of the continuous skill (heading: 3-D skills only).
        skill_index: slider of the discrete skill.
        goal_x, goal_y, goal_yaw: the goal [m], [m], [deg] (yaw: 3-D skills with a heading only).
    """

    def __init__(self, server: viser.ViserServer, player: Player, controls: Controls, about: str) -> None:
        gui, prior = server.gui, player.prior
        names = [n for n, m in MODES.items() if m != "goal" or player.goal_controller is not None]
        with gui.add_folder("Skills", order=1.0):
            gui.add_markdown(about)
            start = next(n for n in names if MODES[n] == controls.mode)
            self.mode = gui.add_dropdown("mode", names, initial_value=start)
            self.direction = self.magnitude = self.heading = self.skill_index = None
            if prior.discrete:
                self.skill_index = gui.add_slider("skill", 0, prior.width - 1, 1, controls.skill_index % prior.width)
            else:
                self.direction = gui.add_slider("direction [deg]", -180.0, 180.0, 1.0, _degrees(controls.direction_deg),
                                                hint="where z points in the latent plane")
                if prior.distribution != "sphere":
                    self.magnitude = gui.add_slider("magnitude", 0.0, 1.0, 0.01, controls.magnitude,
                                                    hint=f"‖z‖ as a fraction of the skill radius {prior.radius:g}")
                if prior.width == 3:
                    self.heading = gui.add_slider("heading", -1.0, 1.0, 0.01, controls.heading,
                                                  hint="the third latent component, as a fraction of ‖z‖")
        self.goal_x = self.goal_y = self.goal_yaw = None
        if player.goal_controller is not None:
            with gui.add_folder("Goal", order=2.0):
                g = controls.goal
                self.goal_x = gui.add_number("goal x [m]", float(g[0]), step=0.1, hint="from each world's spawn")
                self.goal_y = gui.add_number("goal y [m]", float(g[1]), step=0.1, hint="from each world's spawn")
                if player.has_heading:
                    yaw = _degrees(g[2]) if len(g) == 3 else 0.0
                    self.goal_yaw = gui.add_slider("goal yaw [deg]", -180.0, 180.0, 1.0, yaw)
        self._skill = [h for h in (self.direction, self.magnitude, self.heading, self.skill_index) if h is not None]
        self._goal = [h for h in (self.goal_x, self.goal_y, self.goal_yaw) if h is not None]
        self.mode.on_update(lambda _: self._show())
        self._show()

    def _show(self) -> None:
        """Only the controls of the chosen mode can be changed."""
        goal = MODES[self.mode.value] == "goal"
        for h in self._skill:
            h.disabled = goal
        for h in self._goal:
            h.disabled = not goal

    def controls(self) -> Controls:
        """The controls the page shows now."""

        def value(handle, default):
            return default if handle is None else handle.value

        goal = (float(self.goal_x.value), float(self.goal_y.value)) if self.goal_x is not None else (0.0, 0.0)
        return Controls(mode=MODES[self.mode.value], direction_deg=float(value(self.direction, 0.0)),
                        magnitude=float(value(self.magnitude, 1.0)), heading=float(value(self.heading, 0.0)),
                        skill_index=int(value(self.skill_index, 0)),
                        goal=goal + ((float(self.goal_yaw.value),) if self.goal_yaw is not None else ()))
