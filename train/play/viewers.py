"""Newton's viewers as ``csd play --viewer`` names them, each checked before the worlds are built, and what
the scene draws besides the robots (the goals)."""

from __future__ import annotations

import errno
import ipaddress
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
ARROW = 0.5
"""[m] length of the goal yaw's arrow."""


def check_viewer(cfg: PlayConfig) -> None:
    """What ``cfg``'s viewer needs that can be checked before any work: its package, a free port, a writable
    ``--record`` folder; a ValueError names the flag."""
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
    """The Newton viewer of ``cfg.viewer`` (``fps``: frames per second of a USD file)."""
    if cfg.viewer == "viser":
        from newton.viewer import ViewerViser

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


def frame_worlds(viewer, offsets: np.ndarray) -> None:
    """Point the camera from above and behind at the middle of the worlds (``offsets`` (N, 3) [m]), far enough
    back to see them all."""
    pitch, yaw = np.radians(CAMERA_PITCH_DEG), np.radians(CAMERA_YAW_DEG)
    front = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    extent = float(np.ptp(offsets[:, :2], axis=0).max()) if len(offsets) > 1 else 0.0
    position = offsets.mean(axis=0) - front * (CAMERA_DISTANCE + extent)
    viewer.set_camera(wp.vec3(*position.astype(np.float32)), CAMERA_PITCH_DEG, CAMERA_YAW_DEG)


class GoalMarkers:
    """The goal of every world drawn at the viewer's offset of that world: a disc of the reach radius, and an
    arrow of the goal yaw where goals have one."""

    def __init__(self, viewer, world_count: int) -> None:
        self.viewer = viewer
        offsets = viewer.world_offsets.numpy() if viewer.world_offsets is not None else np.zeros((world_count, 3))
        self.offsets = np.asarray(offsets, dtype=np.float32)[:world_count]
        self._color = wp.array([wp.vec3(*GOAL_COLOR)], dtype=wp.vec3, device=viewer.device)

    def draw(self, goal: np.ndarray | None) -> None:
        """``goal`` (N, 2 | 3): x, y [m] (and yaw [rad]) per world; ``None`` hides them."""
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
        if g.shape[1] == 3:
            start = where + np.array([0.0, 0.0, 0.02], dtype=np.float32)
            ends = start + ARROW * np.stack((np.cos(g[:, 2]), np.sin(g[:, 2]), np.zeros(n)), axis=1).astype(np.float32)
            self.viewer.log_arrows("/goal/yaw", wp.array(start, dtype=wp.vec3, device=device),
                                   wp.array(ends, dtype=wp.vec3, device=device), GOAL_COLOR, hidden=hidden)
