"""``csd play``'s options: which policy, which viewer and where it serves, and the skill it starts with.

The page's controls start from the skill fields (``mode`` …), which the viewers without controls
(``gl``, ``usd``, ``null``) keep for the whole run. Angles the user types are in degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from csd.config.schema import _check_fields, _require, opt
from csd.policies import SHIPPED

Viewer = Literal["viser", "gl", "usd", "null"]
Mode = Literal["skill", "spread", "goal"]
RECORD_SUFFIXES: dict[str, tuple[str, ...]] = {"viser": (".viser",), "usd": (".usd", ".usda", ".usdc")}
"""What ``--record`` writes with each viewer that records."""
VIDEO_SUFFIXES = (".mp4", ".gif")
"""What ``--video`` writes: H.264 in an mp4, or an animated GIF."""
VIDEO_STEPS = 200
"""Policy steps of a ``--video`` without ``--steps``: Isaac Lab's ``play.py --video_length`` default."""


@dataclass(frozen=True)
class PlayConfig:
    """One ``csd play`` session."""

    checkpoint: str = opt(SHIPPED, f"a run's model_<k>.pt, an exported inference.pt, {SHIPPED} (the policy csd "
                                   "ships) or empty (an untrained policy)")
    robot: str = opt("", "the robot of an untrained policy (--checkpoint ''), one of robots/; empty = anymal_c (a "
                         "checkpoint plays the robot it trained)")
    viewer: Viewer = opt("viser", "viser: in the browser, with controls; gl: a desktop window; usd: a USD file "
                                  "(--record); null: none")
    num_envs: int = opt(4, "worlds, side by side in the view")
    spacing: float = opt(4.0, "[m] between neighbouring worlds in the view")
    host: str = opt("127.0.0.1", "address the viser server binds; anything but loopback opens it to the network")
    port: int = opt(8080, "port of the viser server (0: any free port)")
    record: str = opt("", "write the session to this file: FILE.viser (viser, a page that plays back) or FILE.usd "
                          "(usd)")
    video: str = opt("", "render headless into this file instead of a viewer: FILE.mp4 or FILE.gif, one frame per "
                         "policy step (real time), the camera following the worlds, the page's caption in each frame")
    width: int = opt(640, "--video: frame width [px] (even)")
    height: int = opt(360, "--video: frame height [px] (even)")
    steps: int = opt(0, f"policy steps, then stop by itself; 0 = until stopped ({VIDEO_STEPS} with --video)")
    episode_length: int = opt(0, "policy steps before a world starts over (and the N of r_int); 0 = the run's episodes")
    device: str = opt("auto", "cuda:N, cpu, or auto (CUDA when present)")
    paused: bool = opt(False, "start paused (the page's Step advances one policy step)")
    mode: Mode = opt("skill", "skill: one skill for every world; spread: skills spread over the worlds' "
                              "directions; goal: z = φ(s_goal) − φ(s_t) towards --goal")
    direction_deg: float = opt(0.0, "[deg] direction of the skill in the latent plane")
    magnitude: float = opt(1.0, "length of the skill as a fraction of the run's skill radius (0 to 1)")
    heading: float = opt(0.0, "3-D skills: the third latent component as a fraction of the skill's length (-1 to 1)")
    skill_index: int = opt(0, "discrete skills (cassi, dominic): which one")
    goal: tuple[float, ...] = opt((2.0, 0.0), "goal x y [m] from each world's spawn, and for 3-D skills a yaw [deg]")

    def __post_init__(self) -> None:
        _check_fields(self)
        c = "PlayConfig"
        _require(self.num_envs > 0, c, "num_envs", f"must be > 0, got {self.num_envs}")
        _require(self.spacing > 0, c, "spacing", f"must be > 0, got {self.spacing}")
        _require(0 <= self.port <= 65535, c, "port", f"must be in 0 to 65535, got {self.port}")
        _require(self.steps >= 0, c, "steps", f"must be >= 0, got {self.steps}")
        _require(self.episode_length >= 0, c, "episode_length", f"must be >= 0, got {self.episode_length}")
        _require(0 <= self.magnitude <= 1, c, "magnitude", f"must be in 0 to 1, got {self.magnitude}")
        _require(-1 <= self.heading <= 1, c, "heading", f"must be in -1 to 1, got {self.heading}")
        _require(self.skill_index >= 0, c, "skill_index", f"must be >= 0, got {self.skill_index}")
        _require(len(self.goal) in (2, 3) and all(math.isfinite(v) for v in self.goal), c, "goal",
                 f"must be x y or x y yaw, finite, got {' '.join(map(str, self.goal)) or '(none)'}")
        _require(bool(self.host.strip()), c, "host", "must be an address, got an empty one")
        suffixes = RECORD_SUFFIXES.get(self.viewer, ())
        if self.record:
            _require(bool(suffixes), c, "record", f"the {self.viewer} viewer records nothing; "
                     "record with --viewer viser (FILE.viser) or --viewer usd (FILE.usd)")
            _require(Path(self.record).suffix in suffixes, c, "record",
                     f"the {self.viewer} viewer writes {' or '.join(suffixes)} files, got {self.record}")
        _require(self.viewer != "usd" or bool(self.record), c, "record",
                 "--viewer usd writes a file: pass --record FILE.usd")
        for name in ("width", "height"):  # H.264's 4:2:0 chroma takes pixels in pairs
            value = getattr(self, name)
            _require(value >= 16 and value % 2 == 0, c, name, f"must be an even number of pixels >= 16, got {value}")
        if self.video:
            _require(Path(self.video).suffix.lower() in VIDEO_SUFFIXES, c, "video",
                     f"writes {' or '.join(VIDEO_SUFFIXES)} files, got {self.video}")
            _require(not self.record, c, "video", "renders in place of a viewer, which --record records: pass one "
                     "of --video and --record")
            _require(not self.paused, c, "video", "renders every step; --paused has no page to step it from")
