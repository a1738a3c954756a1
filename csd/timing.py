"""Named stage timing: the hook that the env, the PPO hook and the runner offer to a profiler.

Each of them runs its work as named stages under ``with self.stage_timer(name):``; the default does
nothing, and ``csd profile`` installs a synchronising clock instead, so it times the real loops.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

StageTimer = Callable[[str], contextlib.AbstractContextManager]
"""``timer(name)``: a context around one named stage."""


def untimed(name: str) -> contextlib.AbstractContextManager:
    """The default timer: no timing, no synchronisation."""
    return contextlib.nullcontext()
