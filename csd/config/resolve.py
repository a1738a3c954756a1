"""The one resolution step: the run a user asked for, from a config and the fields they gave.

:func:`resolve` is the only place that turns ``device="auto"`` into a device and that applies the presets, each
a starting point that the fields given override: the variant's (:func:`variant_preset`) and, for a new run of
``--device auto`` without CUDA, the quick CPU run's (:data:`QUICK_CPU`). A given field that differs from a preset
wins, and is reported in one line (:attr:`Resolved.notes`). The fields given are the flags on the command line
and, of a ``--config`` file, the fields its own variant's preset sets otherwise (:func:`overrides_of`: what the
run that wrote it was given); every other value of a file is a starting point too. A stored run's config (a
resume, an evaluation) is the run: only its device resolves. The resolved config names its device (``auto``
resolved), as the configs Isaac Lab dumps into a run's log do.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import torch

from csd.checks import check_device
from csd.config.flags import flag_text
from csd.config.robot import robot_values
from csd.config.schema import EnvConfig, TrainConfig
from csd.config.serial import differences, preset
from robots import get_robot

COMMAND_LINE = "the command line"
"""The source of a field given by its flag (:func:`resolve`'s ``given``); any other source is a file's name."""
QUICK_CPU = {"env.num_envs": 16, "iterations": 10}
"""The quick CPU run of a new run of ``--device auto`` without CUDA."""


def variant_preset(env: EnvConfig, variant: str) -> dict[str, Any]:
    """The fields (dotted paths) that one of the paper's ablations (appendix) sets, given the run's ``env``.

    * ``full``: termination on base contact (and every configured extrinsic term);
    * ``intrinsic-only``: no extrinsic terms, no termination;
    * ``termination``: no extrinsic terms, termination on base contact;
    * ``contact-avoidance``: termination and the ``collisions`` term alone (its configured weight, else
      the default).
    """
    if variant == "full":
        return {"env.terminate_on_base_contact": True}
    if variant in ("intrinsic-only", "termination"):
        return {"env.reward_terms": (), "env.reward_weights": (),
                "env.terminate_on_base_contact": variant == "termination"}
    if variant == "contact-avoidance":
        weights = dict(zip(env.reward_terms, env.reward_weights))
        if "collisions" not in weights:
            default = EnvConfig()
            weights = dict(zip(default.reward_terms, default.reward_weights))
        return {"env.reward_terms": ("collisions",), "env.reward_weights": (weights["collisions"],),
                "env.terminate_on_base_contact": True}
    raise ValueError(f"TrainConfig.variant: unknown variant {variant!r}")


def _value(cfg: Any, path: str) -> Any:
    return functools.reduce(getattr, path.split("."), cfg)


def overrides_of(cfg: TrainConfig) -> tuple[str, ...]:
    """The fields of ``cfg``'s robot's and variant's presets that ``cfg`` sets otherwise (what
    ``TrainConfig.overrides`` records)."""
    values = robot_values(get_robot(cfg.env.scene.robot)) | variant_preset(cfg.env, cfg.variant)
    return tuple(path for path, value in values.items() if _value(cfg, path) != value)


def resolve_device(device: str, local_rank: int = 0, name: str = "TrainConfig.device") -> str:
    """The device of ``device``: ``auto`` is ``cuda:<local_rank>`` where CUDA is present, else the CPU; any other
    is checked (:func:`csd.checks.check_device`, its error naming ``name``)."""
    if device == "auto":
        return f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu"
    return check_device(device, name)


def describe(path: str, value: Any, source: str = COMMAND_LINE) -> str:
    """A given field as a message names it: its flag as typed, or the field and its value from a file."""
    if source == COMMAND_LINE:
        return flag_text(path.split(".")[-1], value)
    if isinstance(value, (list, tuple)):
        shown = " ".join(map(str, value)) or "(none)"
    else:
        shown = str(value).lower() if isinstance(value, bool) else value
    return f"{path} {shown} (from {source})"


def _flags(values: Mapping[str, Any]) -> str:
    return " ".join(flag_text(path.split(".")[-1], value) for path, value in values.items())


@dataclass(frozen=True)
class Resolved:
    """A resolved config (a concrete device, the presets applied) and the lines that say what was overridden."""

    config: TrainConfig
    notes: tuple[str, ...] = ()


def resolve(cfg: TrainConfig, given: Mapping[str, str] | None = None, *, stored: bool = False,
            quick_cpu: bool = False, local_rank: int = 0) -> Resolved:
    """``cfg`` resolved: the device of ``cfg.device`` (:func:`resolve_device`) and, unless ``stored`` (a stored
    run's config, which is the run), the presets in the fields not in ``given``, in this order:

    1. the robot's (:func:`csd.config.robot.robot_values` of the robot ``cfg.env.scene.robot`` names: its gains,
       action scale and heights);
    2. the variant's (:func:`variant_preset`);
    3. with ``quick_cpu`` (a new training run), where ``device`` is ``auto`` and there is no CUDA, :data:`QUICK_CPU`.

    ``given``: {dotted path: source}, the fields the user gave and where each came from (:data:`COMMAND_LINE`, or a
    ``--config`` file's name); ``None``: those that differ from the defaults, as flags. The result records the
    variant's overrides in ``TrainConfig.overrides``.
    """
    if given is None:
        given = {path: COMMAND_LINE for path, _, _ in differences(TrainConfig(), cfg) if path != "overrides"}
    source = given.get("device", COMMAND_LINE)
    device = resolve_device(cfg.device, local_rank,
                            "TrainConfig.device" + ("" if source == COMMAND_LINE else f" (from {source})"))
    notes: list[str] = []
    if not stored:
        # (name in messages, {path: value}, what the note opens with where the preset is said even unoverridden)
        presets = [(f"--robot {cfg.env.scene.robot}", robot_values(get_robot(cfg.env.scene.robot)), None),
                   (f"--variant {cfg.variant}", variant_preset(cfg.env, cfg.variant), None)]
        if quick_cpu and cfg.device == "auto" and device == "cpu":
            presets.append(("the quick CPU run", QUICK_CPU, "no CUDA device: a quick CPU run"))
        for name, values, opening in presets:
            cfg, applied = preset(cfg, values, given)
            over = [(path, _value(cfg, path)) for path in values if path in given and _value(cfg, path) != values[path]]
            parts = [] if opening is None else [opening + (f" with {_flags(applied)}" if applied else "")]
            if over:
                parts.append(f"{', '.join(describe(path, now, given[path]) for path, now in over)} "
                             f"override{'s' if len(over) == 1 else ''} {name}, which sets {_flags(values)}")
            if parts:
                notes.append("; ".join(parts))
        cfg = replace(cfg, overrides=overrides_of(cfg))
    return Resolved(replace(cfg, device=device), tuple(notes))
