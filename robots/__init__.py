"""Robot descriptions as frozen data (:mod:`robots.spec`), the registry that names them, and where their authored
USD lies."""

from __future__ import annotations

from pathlib import Path

from robots.anymal_c import ANYMAL_C
from robots.spec import Body, Collision, Drive, Joint, Leg, Robot, Source

ROBOTS: dict[str, Robot] = {"anymal_c": ANYMAL_C}
USD_DIR = Path(__file__).resolve().parent
"""The folder of the committed USD authored from each robot's data."""


def get_robot(name: str) -> Robot:
    """The robot registered as ``name``."""
    if name not in ROBOTS:
        raise ValueError(f"unknown robot {name!r}; known: {', '.join(sorted(ROBOTS))}")
    return ROBOTS[name]


def usd_files(name: str, folder: Path = USD_DIR) -> tuple[Path, Path]:
    """The robot's USD and the scene USD that references it by that file name, in ``folder``."""
    return folder / f"{name}.usda", folder / f"{name}_scene.usda"


__all__ = ["ANYMAL_C", "ROBOTS", "USD_DIR", "Body", "Collision", "Drive", "Joint", "Leg", "Robot", "Source",
           "get_robot", "usd_files"]
