"""Robot descriptions as frozen data (:mod:`robots.spec`), the registry that names them, and where their authored
USD lies.

Every module of this package but ``spec`` is one robot, its value ``ROBOT``, registered under the module's name:
``csd scene import`` writes such a module, and it is known from then on.
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

from robots.anymal_c import ANYMAL_C
from robots.spec import Body, Collision, Drive, Joint, Leg, Robot, Source

USD_DIR = Path(__file__).resolve().parent
"""The folder of the committed USD authored from each robot's data."""
ROBOTS: dict[str, Robot] = {
    info.name: importlib.import_module(f"{__name__}.{info.name}").ROBOT
    for info in sorted(pkgutil.iter_modules([str(USD_DIR)]), key=lambda i: i.name) if info.name != "spec"
}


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
