"""Configs as nested plain-JSON dictionaries and files (a run's ``config.json``, a checkpoint's
``config``), and the field-by-field difference of two configs."""

from __future__ import annotations

import dataclasses
import json
import typing
from collections.abc import Collection
from pathlib import Path
from typing import Any, get_origin

from csd.checks import existing_file
from csd.config.schema import ControlConfig, EnvConfig, PPOConfig, SkillConfig, leaves

RETIRED: dict[type, tuple[str, ...]] = {PPOConfig: ("cuda_graphs", "overlap_updates"), ControlConfig: ("effort_limit",)}
"""Fields an earlier csd wrote, which reading a dictionary accepts and drops. ``cuda_graphs`` and
``overlap_updates`` were folded into ``fast_update``, which on CUDA does what they turned on;
``effort_limit`` (always 80 N·m) is the robot's drive's (``robots/``)."""

LEGACY: dict[type, dict[str, Any]] = {ControlConfig: {"actuator": "ideal"},
                                      EnvConfig: {"joint_vel_excess_max": 0.0, "unique_quat": True},
                                      SkillConfig: {"encoder_activation": "relu"}}
"""What a run whose config predates a field ran with, where that differs from today's default: the ideal
drive, the uncapped velocity-limit term, the w ≥ 0 base quaternion, and ReLU encoders. Reading a stored run's config (a checkpoint's, a run directory's
``config.json``) with ``legacy=True`` fills them in, so an old run resumes, evaluates and is described as it
was trained."""


def to_dict(cfg: Any) -> dict:
    """Nested plain-JSON dictionary of a config (tuples become lists)."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def from_dict(cls: type, data: dict, where: str = "", legacy: bool = False) -> Any:
    """Build ``cls`` from a nested dictionary, dropping its :data:`RETIRED` fields and rejecting other
    unknown keys by name (and values of the wrong type: each dataclass checks its fields); integers are
    accepted where a float belongs. ``legacy``: a field the dictionary lacks takes its :data:`LEGACY` value,
    where it has one, instead of its default (a stored run's config)."""
    if not isinstance(data, dict):
        raise ValueError(f"{where or cls.__name__}: must be a JSON object of {cls.__name__} fields, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names - set(RETIRED.get(cls, ()))
    if unknown:
        raise ValueError(f"{where or cls.__name__}: unknown key(s) {sorted(unknown)}")
    kwargs = dict(LEGACY.get(cls, {})) if legacy else {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            if legacy and dataclasses.is_dataclass(hints[f.name]):
                kwargs[f.name] = from_dict(hints[f.name], {}, legacy=True)
            continue
        value, hint = data[f.name], hints[f.name]
        if dataclasses.is_dataclass(hint):
            kwargs[f.name] = from_dict(hint, value, f"{where or cls.__name__}.{f.name}", legacy)
        elif get_origin(hint) is tuple and isinstance(value, list):
            kwargs[f.name] = tuple(value)  # anything else is left to the dataclass's own check to refuse
        else:
            kwargs[f.name] = value
    return cls(**kwargs)


def load(cls: type, path: str | Path, legacy: bool = False) -> Any:
    """Read a JSON config file (the ``config.json`` a run writes is one; ``legacy`` as in :func:`from_dict`, for a
    run's own file, which is always written whole)."""
    p = existing_file(path, "config file")
    try:
        data = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"config file {p} is not valid JSON: {e}") from e
    try:
        return from_dict(cls, data, where=str(p), legacy=legacy)
    except ValueError as e:
        if str(e).startswith(str(p)):  # unknown keys are reported under the file's name already
            raise
        raise ValueError(f"{p}: {e}") from e


def preset(cfg: Any, values: dict[str, Any], given: Collection[str]) -> tuple[Any, dict[str, Any]]:
    """``cfg`` with each field of ``values`` ({dotted path: value}) that is not in ``given`` set to its value, and
    the fields it set: a preset fills in what the user did not say and never overrides what they did."""
    applied = {path: value for path, value in values.items() if path not in given}
    data = to_dict(cfg)
    for path, value in applied.items():
        *parents, leaf = path.split(".")
        node = data
        for name in parents:
            node = node[name]
        node[leaf] = list(value) if isinstance(value, tuple) else value
    return from_dict(type(cfg), data), applied


def stated_fields(cls: type, data: dict) -> set[str]:
    """The dotted paths of the leaf fields of ``cls`` that the nested dictionary ``data`` (a config file) states."""
    out = set()
    for path, _, _ in leaves(cls):
        node = data
        for name in path:
            if not isinstance(node, dict) or name not in node:
                break
            node = node[name]
        else:
            out.add(".".join(path))
    return out


def differences(a: Any, b: Any) -> list[tuple[str, Any, Any]]:
    """``(dotted path, a's value, b's value)`` of every leaf field where configs ``a`` and ``b`` (of one class) differ."""
    da, db = to_dict(a), to_dict(b)
    out = []
    for path, _, _ in leaves(type(a)):
        va, vb = da, db
        for name in path:
            va, vb = va[name], vb[name]
        if va != vb:
            out.append((".".join(path), va, vb))
    return out
