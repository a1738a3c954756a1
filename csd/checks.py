"""Checks of the files, folders and devices a command is given, made before its work, so that a wrong
path or device fails at once with the name of the flag or field it came from."""

from __future__ import annotations

import os
from pathlib import Path

import torch


def existing_file(path: str | Path, what: str) -> Path:
    """``path`` if it is a file, else a FileNotFoundError that says what was looked for and where."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    return path


def writable_folder(folder: str | Path, name: str, create: bool = True) -> Path:
    """``folder``, created if missing, once it is known to be writable; else a ValueError naming ``name``
    (the flag or field it came from). Called before a command's work, so no result is lost to its output.
    ``create=False`` checks the same without creating anything (for a check made before a step that may
    still fail, so no empty folder is left behind)."""
    folder = Path(folder)
    if not create:
        probe = folder
        while not probe.exists() and probe != probe.parent:
            probe = probe.parent
        if probe.is_dir() and os.access(probe, os.W_OK | os.X_OK):
            return folder
        reason = "not a folder" if probe.exists() and not probe.is_dir() else "not writable"
        raise ValueError(f"{name}: cannot create {folder}: {probe} is {reason}")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"{name}: cannot create {folder}: {e.strerror or e}") from e
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"{name}: {folder} is not writable")
    return folder


def check_device(device: str, name: str = "device") -> str:
    """``device`` if it is the CPU or a CUDA device that torch sees here, else a ValueError that names
    ``name`` (the field or flag it came from) and says what this machine has, instead of an error deep
    inside Warp or torch."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        dev = None
    if dev is None or dev.type not in ("cpu", "cuda"):
        raise ValueError(f"{name}: {device!r} is not a device (cpu, cuda or cuda:N)")
    if dev.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise ValueError(f"{name}: {device!r} asked for, but this torch ({torch.__version__}) sees no CUDA device")
        if dev.index is not None and dev.index >= count:
            have = "one CUDA device, cuda:0" if count == 1 else f"{count} CUDA devices, cuda:0 to cuda:{count - 1}"
            raise ValueError(f"{name}: {device!r} asked for, but this machine has {have}")
    return device
