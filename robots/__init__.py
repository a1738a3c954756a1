"""Robot descriptions as frozen data, and the registry that names them."""

from __future__ import annotations

from robots.anymal_c import ANYMAL_C, Body, Collision, Foot, Joint, Robot

ROBOTS: dict[str, Robot] = {"anymal_c": ANYMAL_C}


def get_robot(name: str) -> Robot:
    """The robot registered as ``name``."""
    if name not in ROBOTS:
        raise ValueError(f"unknown robot {name!r}; known: {', '.join(sorted(ROBOTS))}")
    return ROBOTS[name]


__all__ = ["ANYMAL_C", "ROBOTS", "Body", "Collision", "Foot", "Joint", "Robot", "get_robot"]
