"""A run directory, for the training that writes it and the evaluation that reads it.

It holds ``config.json`` (the resolved :class:`csd.config.TrainConfig`, loadable with ``csd.config.load``),
``git.json`` (:func:`git_revision` of the run's start), ``networks.txt`` (rsl-rl's description of the
networks), TensorBoard event files of the scalars named below, checkpoints ``model_<k>.pt`` after k completed
iterations, once resumed, ``resumes.json`` (one record per resumed chunk, with its own revision) and, with
``--video-interval``, the clips ``videos/iteration_<k>.mp4`` after k completed iterations.
"""

from __future__ import annotations

import json
import os
import subprocess
from datetime import datetime
from pathlib import Path

from csd.env.contract import DISTANCE_MAX, DISTANCE_MEAN

CONFIG = "config.json"
GIT = "git.json"
NETWORKS = "networks.txt"
RESUMES = "resumes.json"
EVENTS = "events.out.tfevents.*"
"""The TensorBoard event files (a run resumed in chunks has one per chunk)."""

ITERATION_TAG = "Perf/steps_per_s"
"""A TensorBoard scalar that every iteration logs."""
TIME_TAGS = ("Perf/collection_time", "Perf/learning_time")
"""[s] The TensorBoard scalars of each iteration's collection and learning time."""
VIDEO_TAG = "Video/skills"
"""The TensorBoard video (an animated image) of each ``--video-interval`` clip."""
UNKNOWN_REVISION = {"revision": "unknown", "dirty": None}
"""What :func:`git_revision` says outside a git checkout."""
_REPO = Path(__file__).resolve().parents[1]


def log_tag(key: str) -> str:
    """The TensorBoard tag of an env's ``extras["log"]`` key (rsl-rl's keys start with "/" for namespacing)."""
    return key.lstrip("/")


CURVE_TAGS = (log_tag(DISTANCE_MEAN), log_tag(DISTANCE_MAX))
"""The travelled-distance curves over training: the mean and the max per episode [m]."""


def checkpoint(run_dir: Path, iteration: int) -> Path:
    """The checkpoint after ``iteration`` completed iterations."""
    return run_dir / f"model_{iteration}.pt"


def clip(run_dir: Path, iteration: int) -> Path:
    """The ``--video-interval`` clip after ``iteration`` completed iterations."""
    return run_dir / "videos" / f"iteration_{iteration}.mp4"


def checkpoints(run_dir: Path) -> list[Path]:
    """The run's checkpoints (``model_<k>.pt``), by iteration."""
    found = [p for p in run_dir.glob("model_*.pt") if p.stem.removeprefix("model_").isdigit()]
    return sorted(found, key=lambda p: int(p.stem.removeprefix("model_")))


def default_run_dir(method: str) -> Path:
    """Where a run goes when none is named: ``runs/<method>-<start time>``."""
    return Path("runs") / f"{method}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"


def git_revision(repo: Path = _REPO) -> dict:
    """``{"revision": HEAD, "dirty": bool}`` of the source tree, else :data:`UNKNOWN_REVISION` (read-only git calls)."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, check=True)
        status = subprocess.run(["git", "status", "--porcelain"], cwd=repo, capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return dict(UNKNOWN_REVISION)
    return {"revision": head.stdout.strip(), "dirty": bool(status.stdout.strip())}


def read_record(path: Path, default):
    """A run directory's JSON record ``path`` (``git.json``, ``resumes.json``), ``default`` where it is absent;
    one that cannot be read is refused by name."""
    if not path.is_file():
        return default
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{path} cannot be read as JSON: {e}") from e


def revisions(run_dir: Path) -> list[dict]:
    """The revision of the run's start and of every resumed chunk, in order."""
    first = read_record(run_dir / GIT, UNKNOWN_REVISION)
    return [first, *(r.get("git", UNKNOWN_REVISION) for r in read_record(run_dir / RESUMES, []))]


def write_once(path: Path, text: str, keep: bool) -> None:
    """``text`` to ``path``, unless ``keep`` and the file is there already."""
    if not (keep and path.exists()):
        path.write_text(text)


def record_resume(run_dir: Path, record: dict) -> None:
    """Append ``record`` to the run's ``resumes.json`` (a list, rewritten whole: a crash keeps the old one)."""
    path = run_dir / RESUMES
    records = read_record(path, [])
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps([*records, record], indent=2) + "\n")
    os.replace(tmp, path)
