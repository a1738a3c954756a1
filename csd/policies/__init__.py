"""The policy csd ships: an inference-only checkpoint (``csd eval export``'s ``inference.pt``) of a run in
``results/``, which ``csd eval`` and ``csd play`` read when no ``--checkpoint`` is given (docs/RESULTS.md)."""

from __future__ import annotations

from pathlib import Path

SHIPPED = "shipped"
"""The ``--checkpoint`` that stands for the shipped policy (the default of ``csd eval`` and ``csd play``)."""
SHIPPED_FILE = Path(__file__).with_name("anymal_c_ours_2d.pt")
"""Ours 2-D on the ANYmal-C, from ``results/ours-lrelu/model_4167.pt``."""
SHIPPED_EVAL = Path("eval-shipped")
"""Where ``csd eval`` writes the shipped policy's results without ``--out`` (not into the installed package)."""


def checkpoint_file(checkpoint: str | Path) -> Path:
    """The file a ``--checkpoint`` names: :data:`SHIPPED_FILE` for :data:`SHIPPED`, else the path itself."""
    return SHIPPED_FILE if str(checkpoint) == SHIPPED else Path(checkpoint)
