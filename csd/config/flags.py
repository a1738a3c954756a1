"""The command line generated from the config dataclasses.

Every leaf field becomes one kebab-case flag named after the field alone (``num_envs`` →
``--num-envs``), so leaf names are unique across the whole tree; :func:`add_arguments` refuses a
collision. The ``help`` metadata of a field is its ``--help`` text.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import types
import typing
from typing import Any, Literal, get_args, get_origin

from csd.config.serial import differences, from_dict, leaves, to_dict


def flag_leaves(cls: type) -> list:
    """:func:`csd.config.serial.leaves` of ``cls`` less the fields that are no flag (``metadata["flag"]`` false: a
    record the run writes, not a setting)."""
    return [leaf for leaf in leaves(cls) if leaf[1].metadata.get("flag", True)]


def flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def command_line(cfg: Any, base: Any | None = None) -> list[str]:
    """The flags that turn ``base`` (default: the defaults of ``cfg``'s class) into ``cfg``, one per leaf field that
    differs, in declaration order: parsed by :func:`add_arguments`' flags and applied by :func:`from_args` on
    ``base``, they give ``cfg`` back. A ValueError names a field whose value no flag can give (an empty tuple)."""
    out: list[str] = []
    flags = {".".join(path) for path, _, _ in flag_leaves(type(cfg))}
    for path, _, value in differences(type(cfg)() if base is None else base, cfg):
        if path not in flags:
            continue
        if isinstance(value, (list, tuple)) and not value:
            raise ValueError(f"{path} is empty, which {flag(path.split('.')[-1])} cannot say (it takes one value or more)")
        out += flag_tokens(path.split(".")[-1], value)
    return out


def flag_tokens(name: str, value: Any) -> list[str]:
    """The command-line words that give the field ``name`` the value ``value`` (``--no-`` for false)."""
    if isinstance(value, bool):
        return [flag(name) if value else "--no-" + flag(name)[2:]]
    if isinstance(value, (list, tuple)):
        return [flag(name), *map(str, value)]
    return [flag(name), str(value)]


def flag_text(name: str, value: Any) -> str:
    """:func:`flag_tokens` as one string, for messages (an empty list reads ``--name`` with nothing after it)."""
    return " ".join(flag_tokens(name, value))


def add_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    """One flag per leaf field of ``cls``; defaults are left unset so a ``--config`` file can supply them."""
    seen: dict[str, tuple[str, ...]] = {}
    for path, f, hint in flag_leaves(cls):
        name = path[-1]
        if name in seen:
            raise TypeError(f"config leaf {'.'.join(path)} collides with {'.'.join(seen[name])}")
        seen[name] = path
        default = f.default if f.default is not dataclasses.MISSING else None
        kw: dict[str, Any] = {"dest": "__".join(path), "default": argparse.SUPPRESS}
        text = f.metadata.get("help", "")
        kw["help"] = f"{text} (default: {default})" if text else f"(default: {default})"
        origin = get_origin(hint)
        if hint is bool:
            kw["action"] = argparse.BooleanOptionalAction
        elif origin is Literal:
            kw["choices"] = get_args(hint)
        elif origin is tuple:
            kw["nargs"] = "+"
            kw["type"] = get_args(hint)[0]
        elif origin in (types.UnionType, typing.Union):
            kw["type"] = next(a for a in get_args(hint) if a is not type(None))
        else:
            kw["type"] = hint
        if "type" in kw:
            kw["metavar"] = name.upper()  # the flag's own name, not the dotted path its dest holds
        parser.add_argument(flag(name), **kw)


def from_args(cls: type, args: argparse.Namespace, base: Any | None = None) -> Any:
    """Apply the flags that were given on top of ``base`` (or the defaults)."""
    data = to_dict(base if base is not None else cls())
    dests = {"__".join(path) for path, _, _ in flag_leaves(cls)}
    for key, value in vars(args).items():
        if key not in dests:
            continue
        node = data
        *parents, leaf = key.split("__")
        for p in parents:
            node = node[p]
        node[leaf] = list(value) if isinstance(value, (list, tuple)) else value
    return from_dict(cls, data)


def given_fields(cls: type, args: argparse.Namespace) -> set[str]:
    """The dotted paths (``env.num_envs``) of the leaf fields of ``cls`` whose flags were given in ``args``
    (the flags have no argparse default, so a flag that was not given is absent)."""
    dests = {"__".join(path) for path, _, _ in flag_leaves(cls)}
    return {key.replace("__", ".") for key in vars(args) if key in dests}


def report_cpu_defaults(what: str, applied: dict[str, Any]) -> None:
    """Say on stderr which CPU-sized defaults ``applied`` ({flag: value}) ``what`` runs with."""
    if applied:
        values = ", ".join(f"{k} {' '.join(map(str, v)) if isinstance(v, (list, tuple)) else v}" for k, v in applied.items())
        print(f"{what}: CPU-sized defaults {values} (a flag given on the command line is kept)", file=sys.stderr)
