"""Newton's viewers as ``csd play --viewer`` names them, each checked before the worlds are built, and what
the scene draws besides the robots (each base's trail, the goals)."""

from __future__ import annotations

import contextlib
import errno
import io
import ipaddress
import math
import socket
import sys
from pathlib import Path

import newton
import numpy as np
import warp as wp

from csd.checks import writable_folder
from csd.config.play import PlayConfig
from csd.metrics import REACH_RADIUS

VISER_INSTALL = "pip install 'viser>=1.1.1' (in a csd checkout: pip install -e '.[viewer]')"
"""What installs the browser viewer's package."""
GOAL_COLOR = (0.95, 0.55, 0.1)
CAMERA_PITCH_DEG, CAMERA_YAW_DEG, CAMERA_DISTANCE = -25.0, 45.0, 6.0
"""The camera's view of the worlds: pitch and yaw [deg], distance [m] beyond their extent."""
FOLLOW_SECONDS = 0.5
"""[s] time constant over which a following camera catches up with the worlds, so a step's sway does not shake it."""
ARROW = 0.5
"""[m] length of the goal yaw's arrow."""
GROUND_LIFT = 0.02
"""[m] above the ground for what the scene draws on it (trails, goal lines), so the grid does not hide it."""
TRAIL_SECONDS, TRAIL_EVERY = 5.0, 5
"""How far back [s] each base's trail reaches, and every how many policy steps it takes a point."""
TRAIL_COLORS = ((0.12, 0.47, 0.71), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16), (0.58, 0.40, 0.74),
                (0.09, 0.75, 0.81), (0.89, 0.47, 0.76), (0.55, 0.34, 0.29), (0.50, 0.50, 0.50))
"""One colour per world (world i: i mod 8), none of them the goal's orange."""
LINE_WIDTH = 0.06
"""Width of the trails and goal lines in Newton's units of ``log_lines`` (viser: 100 × that in pixels)."""
OFF_FOR_LEGGED_ROBOTS = ("show_contact_normals", "show_contact_disks", "show_contact_forces", "show_triangles",
                         "picking_enabled")
"""Newton's display options that start on but mean nothing here: contact details without Show Contacts (off),
cloth, and dragging a robot with the mouse."""


def check_viewer(cfg: PlayConfig) -> None:
    """What ``cfg``'s viewer needs that can be checked before any work: its package, a free port, a writable
    ``--record`` folder (or ``--video`` file); a ValueError names the flag."""
    if cfg.video:
        from train.play.video import check_video

        check_video(cfg.video, "--video")
        return
    if cfg.viewer == "viser":
        try:
            import viser
        except ImportError as e:
            raise ValueError(f"--viewer viser needs the viser package: {VISER_INSTALL}") from e
        check_port(cfg.host, cfg.port)
    if cfg.record:
        writable_folder(Path(cfg.record).resolve().parent, "--record", create=False)


def check_port(host: str, port: int) -> None:
    """A ValueError naming ``--port`` when ``host:port`` is taken, or ``--host`` when it is not this machine's
    (viser itself would move on to the next free port, or block)."""
    try:
        family, kind, proto, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
    except socket.gaierror as e:
        raise ValueError(f"--host {host}: not an address ({e.strerror})") from e
    with socket.socket(family, kind, proto) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds: a closed one's port is free
        try:
            s.bind(address)
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                why = f"--port {port}: {host}:{port} is in use; pass another --port (0: any free one)"
            else:
                why = f"--host {host}: cannot serve there ({e.strerror or e})"
            raise ValueError(why) from e


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def make_viewer(cfg: PlayConfig, fps: int):
    """The Newton viewer of ``cfg.viewer``, or the headless one of ``cfg.video`` (``fps``: frames per second of a
    USD file). The folder of ``cfg.record`` is created here, once :func:`check_viewer`'s checks have passed."""
    if cfg.record:
        writable_folder(Path(cfg.record).resolve().parent, "--record")
    if cfg.video:
        from train.play.video import headless_viewer

        return headless_viewer(cfg.width, cfg.height, "--video")
    if cfg.viewer == "viser":
        from newton.viewer import ViewerViser

        with contextlib.redirect_stdout(io.StringIO()):  # viser prints its banner whatever verbose says
            viewer = ViewerViser(host=cfg.host, port=cfg.port, paused=cfg.paused, label="csd play", verbose=False,
                                 record_to_viser=cfg.record or None)
        if not is_loopback(cfg.host):
            print(f"csd play: --host {cfg.host} opens the viewer to the network: whoever reaches port "
                  f"{viewer.server.get_port()} there can watch and steer", file=sys.stderr)
        return viewer
    if cfg.viewer == "gl":
        from newton.viewer import ViewerGL

        try:
            return ViewerGL(paused=cfg.paused)
        except Exception as e:  # no display, no OpenGL: whatever pyglet or the driver raises
            raise ValueError(f"--viewer gl needs a desktop with OpenGL ({type(e).__name__}: {e}); "
                             "--viewer viser shows the same in a browser") from e
    if cfg.viewer == "usd":
        from newton.viewer import ViewerUSD

        return ViewerUSD(cfg.record, fps=fps, num_frames=None)
    from newton.viewer import ViewerNull

    return ViewerNull(num_frames=sys.maxsize)


def suit_legged_robots(viewer) -> None:
    """Newton's display options as a legged robot needs them (:data:`OFF_FOR_LEGGED_ROBOTS` off); call after
    ``set_model``, which sets them anew."""
    for option in OFF_FOR_LEGGED_ROBOTS:
        setattr(viewer, option, False)


def show_worlds(viewer, env, spacing: float) -> np.ndarray:
    """Give ``viewer`` the ``env``'s worlds (its recording hook), ``spacing`` [m] apart, with the display options
    of :func:`suit_legged_robots`; where it draws each world's origin, float (N, 3) [m]."""
    env.record_to(viewer)
    suit_legged_robots(viewer)
    viewer.set_world_offsets((spacing, spacing, 0.0))
    return world_offsets(viewer, env.num_envs)


def world_offsets(viewer, world_count: int) -> np.ndarray:
    """Where the viewer draws each world's origin, float (N, 3) [m]."""
    offsets = viewer.world_offsets.numpy() if viewer.world_offsets is not None else np.zeros((world_count, 3))
    return np.asarray(offsets, dtype=np.float32)[:world_count]


def world_spread(points: np.ndarray) -> tuple[np.ndarray, float]:
    """The middle (3,) [m] of ``points`` (N, 3) and their extent [m], the longer side of their box in the plane."""
    extent = float(np.ptp(points[:, :2], axis=0).max()) if len(points) > 1 else 0.0
    return points.mean(axis=0), extent


def aim_camera(viewer, middle: np.ndarray, extent: float) -> None:
    """Point the camera from above and behind at ``middle`` (3,) [m], far enough back to see ``extent`` [m]."""
    pitch, yaw = np.radians(CAMERA_PITCH_DEG), np.radians(CAMERA_YAW_DEG)
    front = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    position = middle - front * (CAMERA_DISTANCE + extent)
    viewer.set_camera(wp.vec3(*position.astype(np.float32)), CAMERA_PITCH_DEG, CAMERA_YAW_DEG)


def frame_worlds(viewer, offsets: np.ndarray) -> None:
    """Point the camera at the middle of the worlds (``offsets`` (N, 3) [m]), far enough back to see them all."""
    aim_camera(viewer, *world_spread(offsets))


class FollowCamera:
    """The camera of :func:`frame_worlds` aimed at where the robots are, so that it frames every world as they
    walk: the worlds drawn at ``offsets`` (N, 3) [m], one policy step of ``dt`` [s] between two calls of
    :meth:`follow`, eased over :data:`FOLLOW_SECONDS`."""

    def __init__(self, viewer, offsets: np.ndarray, dt: float, base: np.ndarray) -> None:
        self.viewer, self.offsets = viewer, offsets
        self._ease = 1.0 - math.exp(-dt / FOLLOW_SECONDS)
        self.snap(base)

    def snap(self, base: np.ndarray) -> None:
        """Look at the bases (N, 3) [m] at once (a fresh start)."""
        self.middle, self.extent = world_spread(self._points(base))
        aim_camera(self.viewer, self.middle, self.extent)

    def _points(self, base: np.ndarray, goal: np.ndarray | None = None) -> np.ndarray:
        """Where the view must reach: each base, on the ground (its bobbing would shake the view), and goal."""
        points = [self.offsets.copy() for _ in range(1 if goal is None else 2)]
        for p, xy in zip(points, (base, goal)):
            p[:, :2] += xy[:, :2]
        return np.concatenate(points)

    def follow(self, base: np.ndarray, goal: np.ndarray | None = None) -> None:
        """Turn towards the bases (N, 3) [m] (and the goals (N, 2 | 3), x, y [m] first), each in its world."""
        middle, extent = world_spread(self._points(base, goal))
        self.middle = self.middle + self._ease * (middle - self.middle)
        self.extent += self._ease * (extent - self.extent)
        aim_camera(self.viewer, self.middle, self.extent)


def _vec3s(viewer, points: np.ndarray) -> wp.array:
    return wp.array(np.ascontiguousarray(points, dtype=np.float32), dtype=wp.vec3, device=viewer.device)


def on_ground(offsets: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Points in the view just above the ground at ``xy`` (N, ..., 2) [m] of each world drawn at ``offsets``
    (N, 3), float (N, ..., 3)."""
    xyz = np.concatenate((xy, np.full((*xy.shape[:-1], 1), GROUND_LIFT, dtype=xy.dtype)), axis=-1)
    return xyz + offsets.reshape(len(offsets), *[1] * (xy.ndim - 2), 3)


class Trails:
    """Each world's base path over the last :data:`TRAIL_SECONDS` drawn on the ground, one colour per world, as
    a fixed number of segments (a viewer updates them in place): the points it took, then the base now. A world
    that starts over starts a new trail."""

    def __init__(self, viewer, offsets: np.ndarray, dt: float, base: np.ndarray) -> None:
        self.viewer, self.offsets = viewer, offsets
        self._points = np.repeat(base[:, None, :2], max(2, round(TRAIL_SECONDS / (dt * TRAIL_EVERY))) + 1, axis=1)
        self._taken = 0
        n, k = self._points.shape[:2]
        colors = np.array([TRAIL_COLORS[i % len(TRAIL_COLORS)] for i in range(n)], dtype=np.float32)
        self._colors = _vec3s(viewer, np.repeat(colors, k - 1, axis=0))

    def restart(self, base: np.ndarray, worlds: np.ndarray | None = None) -> None:
        """Trails of ``worlds`` (bool (N,); all when ``None``) that start anew at ``base`` (N, 3)."""
        worlds = slice(None) if worlds is None else worlds
        self._points[worlds] = base[worlds, None, :2]

    def step(self, base: np.ndarray, restarted: np.ndarray) -> None:
        """The bases (N, 3) after a policy step in which the worlds ``restarted`` (bool (N,)) started over."""
        self._points[:, -1] = base[:, :2]
        self.restart(base, restarted)
        self._taken += 1
        if self._taken % TRAIL_EVERY == 0:  # the base now stays, and the next steps draw on from it
            self._points[:, :-1] = self._points[:, 1:]

    def draw(self) -> None:
        where = on_ground(self.offsets, self._points)
        self.viewer.log_lines("/trails", _vec3s(self.viewer, where[:, :-1].reshape(-1, 3)),
                              _vec3s(self.viewer, where[:, 1:].reshape(-1, 3)), self._colors, width=LINE_WIDTH)


class GoalMarkers:
    """The goal of every world drawn at the viewer's offset of that world: a disc of the reach radius, a line to
    it from the base, and an arrow of the goal yaw where goals have one."""

    def __init__(self, viewer, offsets: np.ndarray) -> None:
        self.viewer, self.offsets = viewer, offsets
        self._color = wp.array([wp.vec3(*GOAL_COLOR)], dtype=wp.vec3, device=viewer.device)

    def draw(self, goal: np.ndarray | None, base: np.ndarray) -> None:
        """``goal`` (N, 2 | 3): x, y [m] (and yaw [rad]) per world, ``None`` hides them; ``base`` (N, 3): where
        the bases are [m], each in its world."""
        hidden = goal is None
        n = len(self.offsets)
        g = np.zeros((n, 3), dtype=np.float32) if hidden else np.asarray(goal, dtype=np.float32)
        where = self.offsets.copy()
        where[:, :2] += g[:, :2]
        pose = np.zeros((n, 7), dtype=np.float32)
        pose[:, :3] = where + np.array([0.0, 0.0, 0.01], dtype=np.float32)
        pose[:, 6] = 1.0
        device = self.viewer.device
        self.viewer.log_shapes("/goal/disc", newton.GeoType.CYLINDER, (REACH_RADIUS, 0.005),
                               wp.array(pose, dtype=wp.transform, device=device), colors=self._color, hidden=hidden)
        self.viewer.log_lines("/goal/line", _vec3s(self.viewer, on_ground(self.offsets, base[:, :2])),
                              _vec3s(self.viewer, on_ground(self.offsets, g[:, :2])), GOAL_COLOR, width=LINE_WIDTH,
                              hidden=hidden)
        if g.shape[1] == 3:
            start = where + np.array([0.0, 0.0, 0.02], dtype=np.float32)
            ends = start + ARROW * np.stack((np.cos(g[:, 2]), np.sin(g[:, 2]), np.zeros(n)), axis=1).astype(np.float32)
            self.viewer.log_arrows("/goal/yaw", _vec3s(self.viewer, start), _vec3s(self.viewer, ends), GOAL_COLOR,
                                   hidden=hidden)


def fold_display_options(viewer) -> None:
    """Newton's Visualization folder of a ViewerViser, closed by default: it stays last in the panel, behind
    csd's controls and plots. viser keeps the link from a control to its folder to itself, and Newton the
    folder's handle."""
    control = next(iter(viewer._viewer_option_handles.values()))
    folder = viewer.server.gui._container_handle_from_uuid[control._impl.parent_container_id]
    folder.expand_by_default = False
