"""Shared test fixtures: the repository root, the reference data directory, a quiet Warp, a small
ANYmal training runner, a stage timer that marks where each stage of its loop begins, and a log of the
torch ops a block dispatches."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import pytest
import warp as wp
from torch.utils._python_dispatch import TorchDispatchMode

REPO = Path(__file__).resolve().parent.parent

wp.config.quiet = True


class _OpLog(TorchDispatchMode):
    """``with _OpLog() as log:`` records in ``log.funcs`` every aten op the block dispatches, in order."""

    def __init__(self) -> None:
        super().__init__()
        self.funcs: list = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.funcs.append(func)
        return func(*args, **(kwargs or {}))


@pytest.fixture
def op_log() -> type[_OpLog]:
    """The op-recording dispatch mode (a class: one instance per ``with`` block)."""
    return _OpLog


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """Reference data (only the URDF comparison reads it): $CSD_TEST_SHARED, default <repo>/../shared."""
    return Path(os.environ.get("CSD_TEST_SHARED", REPO.parent / "shared"))


@pytest.fixture
def anymal_runner():
    """``make(device)`` → a training runner on an 8-world ANYmal env with 8-step episodes and rollouts of 10 steps
    (so one crosses episode ends), built as ``csd train`` builds one (:func:`train.skill_runner.build_run`), with
    networks and updates no bigger than the collection and the update paths need; its env is ``runner.env``."""

    def make(device: str):
        from csd.config import EnvConfig, ObjectiveConfig, PPOConfig, SkillConfig, TrainConfig
        from train.skill_runner import build_run

        return build_run(TrainConfig(
            device=device, env=EnvConfig(num_envs=8, episode_length=8), skill=SkillConfig(encoder_hidden=(16,)),
            objective=ObjectiveConfig(encoder_epochs=1, encoder_mini_batches=2),
            ppo=PPOConfig(actor_hidden=(16,), critic_hidden=(16,), num_steps_per_env=10, num_learning_epochs=1,
                          num_mini_batches=2)))

    return make


class StageMarks:
    """A runner's stage timer, and its algorithm's (``SkillRunner.learn``'s and ``SkillPPO``'s named stages): each
    entry into a stage is noted in ``marks`` as ``(name, at())`` and passed to ``on_enter(name, count)``, where
    ``count`` is how often that stage has been entered."""

    def __init__(self, runner, at=lambda: None, on_enter=lambda name, count: None) -> None:
        self.marks: list[tuple[str, object]] = []
        self.counts: dict[str, int] = {}
        self._at, self._on_enter = at, on_enter
        runner.stage_timer = runner.alg.stage_timer = self

    @contextlib.contextmanager
    def __call__(self, name: str):
        self.counts[name] = self.counts.get(name, 0) + 1
        self.marks.append((name, self._at()))
        self._on_enter(name, self.counts[name])
        yield


@pytest.fixture
def stage_marks() -> type[StageMarks]:
    return StageMarks
