"""The training runner: an rsl-rl ``OnPolicyRunner`` around :class:`csd.ppo.SkillPPO`, and :func:`train`.

A run directory holds ``config.json`` (the resolved :class:`csd.config.TrainConfig`, loadable with
``csd.config.load``), ``git.json`` (revision and dirty flag), ``networks.txt`` (rsl-rl's description of
the networks), TensorBoard event files and checkpoints ``model_<k>.pt`` after k completed iterations.
``TrainConfig.iterations`` is the total: a resumed run carries on until it is reached. A resume runs the
checkpoint's own config (only the :data:`RESUMABLE` fields may change), leaves ``config.json`` and
``git.json`` as the run's start wrote them and appends what it ran and changed to ``resumes.json``.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import dataclasses
import io
import json
import math
import os
import signal
import subprocess
import threading
import time
from collections.abc import Collection
from datetime import datetime
from pathlib import Path

import torch
from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner
from tqdm import tqdm

from csd.config import (EnvConfig, TrainConfig, check_device, differences, flag, from_args, report_cpu_defaults,
                        to_dict, writable_folder)
from csd.encoder import encoder_columns
from csd.envs import ANYMAL, build_env
from csd.objectives import skill_prior
from csd.ppo import SkillPPO, rsl_rl_cfg
from csd.skills import SkillSampler
from csd.timing import StageTimer, untimed
from train.checkpoint import SIGNATURE_DEFAULTS, env_of, read_checkpoint, run_config

QUICK_CPU = {"env.num_envs": 16, "iterations": 10}
"""The quick CPU run of ``--device auto`` without CUDA: these fields, where they were not given."""
RESUMABLE = ("iterations", "save_interval", "max_minutes", "keep_checkpoints", "device", "run_dir")
"""The fields a resumed run may change (how long it runs, where, and how it checkpoints); the others are the run's."""
ITERATION_TAG = "Perf/steps_per_s"
"""A TensorBoard scalar that every iteration logs."""
_REPO = Path(__file__).resolve().parents[1]


class Stopped(KeyboardInterrupt):
    """SIGINT or SIGTERM (preemption, ``timeout``, ``docker stop``) during training, raised at the next env step or
    iteration end after the checkpoint of the last finished iteration; ``exit_code`` is the shell's 128 + signal."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.exit_code = 128 + signum


class _StopSignals:
    """SIGINT and SIGTERM, while installed, recorded in ``signum`` instead of acting at once, so the training
    loop stops where the weights are those of a finished update; a second signal acts as it would without."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict = {}

    def install(self) -> None:
        if threading.current_thread() is threading.main_thread():  # signal handlers are the main thread's
            self._previous = {s: signal.signal(s, self._record) for s in (signal.SIGINT, signal.SIGTERM)}

    def _record(self, signum: int, frame) -> None:
        self.signum = signum
        signal.signal(signum, self._previous[signum])

    def restore(self) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous = {}


def variant_env(env: EnvConfig, variant: str) -> EnvConfig:
    """The env of one of the paper's ablations (appendix), derived from ``env``.

    * ``full``: every configured extrinsic term, termination on base contact;
    * ``intrinsic-only``: no extrinsic terms, no termination;
    * ``termination``: no extrinsic terms, termination on base contact;
    * ``contact-avoidance``: termination and the ``collisions`` term alone (its configured weight, else
      the default).
    """
    if variant == "full":
        return dataclasses.replace(env, terminate_on_base_contact=True)
    if variant == "intrinsic-only":
        return dataclasses.replace(env, reward_terms=(), reward_weights=(), terminate_on_base_contact=False)
    if variant == "termination":
        return dataclasses.replace(env, reward_terms=(), reward_weights=(), terminate_on_base_contact=True)
    if variant == "contact-avoidance":
        weights = dict(zip(env.reward_terms, env.reward_weights))
        if "collisions" not in weights:
            default = EnvConfig()
            weights = dict(zip(default.reward_terms, default.reward_weights))
        return dataclasses.replace(
            env, reward_terms=("collisions",), reward_weights=(weights["collisions"],), terminate_on_base_contact=True
        )
    raise ValueError(f"TrainConfig.variant: unknown variant {variant!r}")


def git_revision(repo: Path = _REPO) -> dict:
    """``{"revision": HEAD or "unknown", "dirty": bool | None}`` of the source tree (read-only git calls)."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, check=True)
        status = subprocess.run(["git", "status", "--porcelain"], cwd=repo, capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return {"revision": "unknown", "dirty": None}
    return {"revision": head.stdout.strip(), "dirty": bool(status.stdout.strip())}


class _EpisodeStats:
    """Per-iteration reduction of ``extras["log"]``, on the device until read.

    Scalar entries are the env's means over the worlds whose episode ended at that step (0 where none
    did), so they are averaged weighted by the number of such worlds; ``*_max`` entries keep the max;
    tensor entries are averaged over their elements.

    The scalar entries of a step are stacked and reduced as one vector: this runs once per env step, and
    per-entry arithmetic there would be a few small kernel launches per entry (about 60 a step for the
    ANYmal env's log), which on a GPU cost more than the env's own stages.
    """

    def __init__(self) -> None:
        # Per tuple of scalar keys: (weighted sums (K,), number of ended worlds ()).
        self._scalars: dict[tuple[str, ...], tuple[torch.Tensor, torch.Tensor]] = {}
        self._sums: dict[str, torch.Tensor] = {}
        self._counts: dict[str, torch.Tensor] = {}

    def add(self, log: dict, dones: torch.Tensor) -> None:
        finished = (dones > 0).sum().float()
        scalars = {}
        for key, value in log.items():
            if not (isinstance(value, torch.Tensor) and value.dtype == torch.float32 and value.device == dones.device):
                value = torch.as_tensor(value, dtype=torch.float32, device=dones.device)
            if key.endswith("_max"):
                total = torch.where(finished > 0, value.max(), value.new_full((), -math.inf))
                previous = self._sums.get(key)
                self._sums[key] = total if previous is None else torch.maximum(previous, total)
                self._counts[key] = self._counts.get(key, 0.0) + finished
            elif value.ndim == 0:
                scalars[key] = value
            else:
                self._sums[key] = self._sums.get(key, 0.0) + value.sum()
                # A fill on the device: a host scalar copied in would be a synchronising copy per step.
                self._counts[key] = self._counts.get(key, 0.0) + torch.full((), float(value.numel()), device=dones.device)
        if scalars:
            keys = tuple(scalars)
            weighted = torch.stack(list(scalars.values())) * finished
            previous = self._scalars.get(keys)
            self._scalars[keys] = (weighted, finished) if previous is None else (previous[0] + weighted, previous[1] + finished)

    def means(self) -> dict[str, float]:
        out, totals, counts = {}, collections.defaultdict(float), collections.defaultdict(float)
        for keys, (sums, count) in self._scalars.items():
            count = float(count)
            for key, value in zip(keys, sums.tolist()):
                totals[key] += value
                counts[key] += count
        for key, count in counts.items():
            if count > 0:
                out[key.lstrip("/")] = totals[key] / count
        for key, total in self._sums.items():
            count = float(self._counts[key])
            if count > 0:
                out[key.lstrip("/")] = float(total) if key.endswith("_max") else float(total) / count
        return out


class SkillRunner(OnPolicyRunner):
    """OnPolicyRunner for :class:`SkillPPO`: tqdm, TensorBoard, csd checkpoints, gloo on CPU.

    Args:
        env: an env that honours the skill contract (docs/ARCHITECTURE.md).
        cfg: the (resolved) training config.
        run_dir: where TensorBoard and checkpoints go; ``None`` writes nothing (non-zero ranks, evaluation).
        device: torch device of the learner.
        skill_sampler: the env's skill hook; its generator travels with checkpoints.
    """

    alg: SkillPPO
    clock = staticmethod(time.monotonic)  # the wall clock max_minutes is measured by

    def __init__(
        self, env: VecEnv, cfg: TrainConfig, run_dir: Path | None, device: str, skill_sampler: SkillSampler | None = None
    ) -> None:
        self.train_config = cfg
        self.skill_sampler = skill_sampler
        # Wraps each named stage of learn() (csd profile installs a synchronising clock).
        self.stage_timer: StageTimer = untimed
        # Wall seconds spent collecting and learning (returns included) since construction, unsynchronised:
        # collection ends at the rollout's one read-back (the finiteness check, on by default), learning at
        # the update's loss read-back, so each includes the device work its launches queued (csd profile
        # reads the differences).
        self.phase_seconds = {"collection": 0.0, "learning": 0.0}
        self.owns_process_group = False
        columns = encoder_columns(cfg.skill.encoder_input, env.state_slices)
        super().__init__(env, rsl_rl_cfg(cfg, int(env.max_episode_length), columns), log_dir=None, device=device)
        self.run_dir = run_dir if self.gpu_global_rank == 0 else None

    def _configure_multi_gpu(self) -> None:
        """rsl-rl's multi-GPU setup from torchrun's variables, with gloo when the device is the CPU."""
        self.gpu_world_size = int(os.getenv("WORLD_SIZE", "1"))
        self.is_distributed = self.gpu_world_size > 1
        self.gpu_local_rank = int(os.getenv("LOCAL_RANK", "0")) if self.is_distributed else 0
        self.gpu_global_rank = int(os.getenv("RANK", "0")) if self.is_distributed else 0
        if not self.is_distributed:
            self.cfg["multi_gpu"] = None
            return
        if not 0 <= self.gpu_global_rank < self.gpu_world_size:
            raise ValueError(f"RANK={self.gpu_global_rank} is outside WORLD_SIZE={self.gpu_world_size}")
        self.cfg["multi_gpu"] = {
            "global_rank": self.gpu_global_rank,
            "local_rank": self.gpu_local_rank,
            "world_size": self.gpu_world_size,
        }
        on_cuda = torch.device(self.device).type == "cuda"
        if on_cuda and torch.device(self.device) != torch.device(f"cuda:{self.gpu_local_rank}"):
            raise ValueError(f"device {self.device!r} does not match LOCAL_RANK={self.gpu_local_rank} (expected cuda:{self.gpu_local_rank})")
        if not torch.distributed.is_initialized():
            torch.distributed.init_process_group(
                backend="nccl" if on_cuda else "gloo", rank=self.gpu_global_rank, world_size=self.gpu_world_size
            )
            self.owns_process_group = True
        if on_cuda:
            torch.cuda.set_device(self.gpu_local_rank)

    # ----------------------------------------------------------------------------------------------

    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = False) -> None:
        """Run ``num_learning_iterations`` more iterations.

        With ``TrainConfig.max_minutes`` set, the loop also ends after the first iteration that finishes
        past that wall time, and the checkpoint below is written for it. SIGINT (Ctrl-C) and SIGTERM stop
        it at the next env step or iteration end, and a ``KeyboardInterrupt`` raised inside it (a second
        Ctrl-C) at once: each writes the checkpoint of the last finished iteration, then raises on
        (:class:`Stopped` for a signal).
        """
        if init_at_random_ep_len:
            # In place: the ANYmal env's counter is a view of the buffer its kernels read (rsl-rl rebinds it).
            buf = self.env.episode_length_buf
            buf.copy_(torch.randint_like(buf, high=int(self.env.max_episode_length)))
        obs = self.env.get_observations().to(self.device)
        self.alg.train_mode()
        if self.is_distributed:
            self.alg.broadcast_parameters()
        writer = None
        if self.run_dir is not None:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(log_dir=str(self.run_dir), flush_secs=10)
        start = self.current_learning_iteration
        end = start + num_learning_iterations
        steps = self.cfg["num_steps_per_env"]
        frames = steps * self.env.num_envs * self.gpu_world_size
        save_interval = self.cfg["save_interval"]
        bar = tqdm(total=end, initial=start, desc=self.train_config.objective.method, unit="it",
                   disable=self.gpu_global_rank != 0, dynamic_ncols=True)
        deadline = self.clock() + 60.0 * self.train_config.max_minutes if self.train_config.max_minutes else math.inf
        stop = _StopSignals()
        stop.install()
        try:
            for it in range(start, end):
                t0 = time.perf_counter()
                episodes = _EpisodeStats()
                check = self.cfg.get("check_for_nan", True)
                finite = torch.ones((), dtype=torch.bool, device=self.device)
                timer = self.stage_timer
                with torch.inference_mode():
                    for _ in range(steps):
                        if stop.signum is not None:
                            raise Stopped(stop.signum)
                        with timer("act"):
                            actions = self.alg.act(obs)
                        obs, rewards, dones, extras = self.env.step(actions.to(self.env.device))
                        obs, rewards, dones = obs.to(self.device), rewards.to(self.device), dones.to(self.device)
                        if check:
                            with timer("check_finite"):
                                # On the device: one host read per rollout instead of several per step.
                                finite &= torch.isfinite(rewards).all() & torch.isfinite(obs["policy"]).all()
                        with timer("storage"):
                            self.alg.process_env_step(obs, rewards, dones, extras)
                        with timer("episode_stats"):
                            episodes.add(extras.get("log", {}), dones)
                    with timer("check_finite"):
                        if check and not bool(finite):
                            raise FloatingPointError(f"non-finite observation or reward in iteration {it}")
                    t1 = time.perf_counter()
                    with timer("returns"):
                        self.alg.compute_returns(obs)
                with timer("update_other"):
                    loss_dict = self.alg.update()
                collect_s, learn_s = t1 - t0, time.perf_counter() - t1
                self.phase_seconds["collection"] += collect_s
                self.phase_seconds["learning"] += learn_s
                self.current_learning_iteration = it + 1
                with timer("episode_stats"):
                    episode_means = episodes.means()
                sps = frames / (collect_s + learn_s)
                if writer is not None:
                    self._write_scalars(writer, it, loss_dict, episode_means, sps, collect_s, learn_s)
                postfix = {"sps": f"{sps:.0f}", "r_int": f"{loss_dict['intrinsic_reward']:.3g}",
                           "r_ext": f"{loss_dict['extrinsic_reward']:.3g}"}
                if "episode/distance_mean" in episode_means:
                    postfix["dist"] = f"{episode_means['episode/distance_mean']:.2f}"
                bar.set_postfix(postfix, refresh=False)
                bar.update(1)
                if self.run_dir is not None and self.current_learning_iteration % save_interval == 0:
                    self._checkpoint()
                if stop.signum is not None:
                    raise Stopped(stop.signum)
                if self._out_of_time(deadline):
                    bar.write(f"max_minutes reached after {self.current_learning_iteration} of {end} iterations")
                    break
            if self.run_dir is not None and self.current_learning_iteration % save_interval != 0:
                self._checkpoint()
        except KeyboardInterrupt as e:
            cause = f"stopped by {e}" if isinstance(e, Stopped) else "interrupted"
            if self.run_dir is not None:
                bar.write(f"{cause} after {self.current_learning_iteration} iterations; checkpoint {self._checkpoint()}")
            raise
        finally:
            stop.restore()
            bar.close()
            if writer is not None:
                writer.close()

    def _out_of_time(self, deadline: float) -> bool:
        """Whether the wall-time budget is spent; under torchrun rank 0's clock decides for every rank, so
        all ranks leave the loop after the same iteration (their gradient all-reduces stay paired)."""
        if not math.isfinite(deadline):
            return False
        late = self.clock() >= deadline
        if self.is_distributed:
            shared = torch.tensor(float(late), device=self.device)
            torch.distributed.broadcast(shared, src=0)
            late = bool(shared)
        return late

    def _write_scalars(self, writer, it: int, loss_dict: dict, episode_means: dict, sps: float,
                       collect_s: float, learn_s: float) -> None:
        skill_keys = ("intrinsic_reward", "extrinsic_reward", "encoder", "encoder_objective", "constraint",
                      "constraint_violation", "skill_error", "lambda")
        for key, value in loss_dict.items():
            writer.add_scalar(f"{'Skill' if key in skill_keys else 'Loss'}/{key}", value, it)
        writer.add_scalar("Loss/learning_rate", self.alg.learning_rate, it)
        writer.add_scalar("Policy/mean_std", self.alg.get_policy().output_std.mean().item(), it)
        writer.add_scalar(ITERATION_TAG, sps, it)
        writer.add_scalar("Perf/collection_time", collect_s, it)
        writer.add_scalar("Perf/learning_time", learn_s, it)
        for key, value in episode_means.items():
            writer.add_scalar(key, value, it)

    # ----------------------------------------------------------------------------------------------
    # Checkpoints

    def checkpoint_path(self, iteration: int) -> Path:
        if self.run_dir is None:
            raise ValueError("this runner has no run directory to checkpoint into")
        return self.run_dir / f"model_{iteration}.pt"

    def _checkpoint(self) -> Path:
        """Save the current iteration's checkpoint, then drop the oldest beyond ``keep_checkpoints``."""
        path = self.checkpoint_path(self.current_learning_iteration)
        self.save(path)
        keep = self.train_config.keep_checkpoints
        if keep > 0:
            # By age, not iteration: a run resumed from an earlier checkpoint keeps what it writes itself.
            saved = [p for p in self.run_dir.glob("model_*.pt") if p.stem.removeprefix("model_").isdigit()]
            saved.sort(key=lambda p: (p.stat().st_mtime_ns, int(p.stem.removeprefix("model_"))))
            for old in saved[:-keep]:
                if old != path:
                    old.unlink(missing_ok=True)
        return path

    def signature(self) -> dict:
        """What a checkpoint must share with this run to be resumed or evaluated by it."""
        obs = self.alg.storage.observations
        c = self.train_config
        return {
            "method": c.objective.method,
            # ASE, CASSI and DOMiNiC draw from their own prior under either setting.
            "prior": "native" if self.alg.objective.own_prior else c.skill.skill_prior,
            "skill_dim": c.skill.skill_dim,
            "num_skills": c.skill.num_skills if self.alg.skill_prior.discrete else None,
            "encoder_input": c.skill.encoder_input,
            "lipschitz": c.objective.lipschitz,
            "state_dim": int(obs["state"].shape[-1]),
            "policy_dim": int(obs["policy"].shape[-1]),
            "critic_dim": int(obs["critic"].shape[-1]),
            "num_actions": int(self.env.num_actions),
            "actor_hidden": list(c.ppo.actor_hidden),
            "critic_hidden": list(c.ppo.critic_hidden),
            "encoder_hidden": list(c.skill.encoder_hidden),
            "obs_normalization": c.ppo.obs_normalization,
        }

    def save(self, path: str | Path, infos: dict | None = None) -> None:
        """Write a checkpoint atomically: a crash mid-write leaves the previous file intact, and a failed
        write (a full disk) removes its partial file and raises an OSError that names the file."""
        path = Path(path)
        saved = self.alg.save()
        saved["iter"] = self.current_learning_iteration
        saved["infos"] = infos
        saved["csd"] = self.signature()
        saved["config"] = to_dict(self.train_config)
        saved["rng"] = {"torch": torch.get_rng_state()}
        if torch.device(self.device).type == "cuda":
            saved["rng"]["cuda"] = torch.cuda.get_rng_state(self.device)
        if self.skill_sampler is not None:
            saved["rng"]["skill_sampler"] = self.skill_sampler.state_dict()
        saved["env"] = {"kind": self.env.kind, "settings": self.env.settings()}
        saved["env_state"] = self.env.state_dict()
        # Serialised in memory first, so that a failed write is a plain OSError with its cause (torch's
        # own file writer reports a full disk as an internal position mismatch).
        data = io.BytesIO()
        torch.save(saved, data)
        tmp = path.with_name(path.name + ".tmp")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(tmp, "wb") as f:
                f.write(data.getbuffer())
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException as e:
            with contextlib.suppress(OSError):
                tmp.unlink(missing_ok=True)
            if isinstance(e, OSError):
                raise OSError(f"cannot write checkpoint {path}: {e.strerror or e}; the earlier checkpoints are kept") from e
            raise

    def load(self, path: str | Path, load_cfg: dict | None = None, strict: bool = True,
             map_location: str | None = None, loaded: dict | None = None) -> dict | None:
        """Load a csd checkpoint; a checkpoint of another method, skill_dim or network shape is refused by name.

        ``load_cfg`` takes rsl-rl's keys (``actor``, ``critic``, ``optimizer``, ``iteration``) plus
        ``encoder`` (φ and λ) and ``rng_env`` (random streams and the env's state, for an exact
        continuation; single process only); ``None`` loads everything, and needs a training checkpoint.
        ``loaded``: the file's contents, where :func:`read_checkpoint` has read them already.
        """
        if loaded is None:
            loaded = read_checkpoint(path, resumable=load_cfg is None, map_location=map_location or self.device)
        ours, theirs = self.signature(), SIGNATURE_DEFAULTS | loaded["csd"]
        mismatches = [f"{k}: checkpoint {theirs.get(k)!r}, this run {v!r}" for k, v in ours.items() if theirs.get(k) != v]
        if mismatches:
            raise ValueError(f"checkpoint {path} does not match this run: " + "; ".join(mismatches))
        if self.alg.load(loaded, load_cfg, strict):
            self.current_learning_iteration = int(loaded["iter"])
        if (load_cfg is None or load_cfg.get("rng_env")) and not self.is_distributed:
            rng = loaded.get("rng", {})
            if "torch" in rng:
                torch.set_rng_state(rng["torch"].cpu())
            if "cuda" in rng and torch.device(self.device).type == "cuda":
                torch.cuda.set_rng_state(rng["cuda"].cpu(), self.device)
            if "skill_sampler" in rng and self.skill_sampler is not None:
                self.skill_sampler.load_state_dict(rng["skill_sampler"])
            if "env_state" in loaded:
                self.env.load_state_dict(loaded["env_state"])
        return loaded["infos"]


# --------------------------------------------------------------------------------------------------


def _resolve_device(cfg: TrainConfig, local_rank: int, given: Collection[str] | None = None,
                    quick: bool = True) -> tuple[TrainConfig, str]:
    """The device of ``cfg.device``; ``auto`` without CUDA (and ``quick``) also sets the :data:`QUICK_CPU`
    fields that are not in ``given`` (dotted paths; ``None``: those that differ from the defaults)."""
    if cfg.device != "auto":
        return cfg, check_device(cfg.device, "TrainConfig.device")
    if torch.cuda.is_available():
        return cfg, f"cuda:{local_rank}"
    if not quick:
        return cfg, "cpu"
    if given is None:
        given = {path for path, _, _ in differences(TrainConfig(), cfg)}
    applied = {path: value for path, value in QUICK_CPU.items() if path not in given}
    report_cpu_defaults("no CUDA device: a quick CPU run", {flag(p.split(".")[-1]): v for p, v in applied.items()})
    flags = argparse.Namespace(**{path.replace(".", "__"): value for path, value in applied.items()})
    return from_args(TrainConfig, flags, cfg), "cpu"


def resumed_config(stored: TrainConfig, asked: TrainConfig, checkpoint: str | Path) -> TrainConfig:
    """``asked``, once it is known to be the checkpoint's run ``stored`` but for :data:`RESUMABLE` fields; a
    change to any other field is refused with its flag's name."""
    changes = [(path, was, now) for path, was, now in differences(stored, asked)
               if path.split(".")[-1] not in RESUMABLE]
    if changes:
        listed = "; ".join(f"{flag(path.split('.')[-1])} ({path}): the run's {was!r}, asked {now!r}"
                           for path, was, now in changes)
        raise ValueError(f"checkpoint {checkpoint}: a resumed run keeps its own config, and this would change it: "
                         f"{listed}. A resume may change only {', '.join(flag(n) for n in RESUMABLE)}; "
                         "start a new run to change the rest")
    return asked


def _run_dir(cfg: TrainConfig, resume: str | None) -> Path:
    if cfg.run_dir:
        return Path(cfg.run_dir)
    if resume is not None:
        return Path(resume).resolve().parent
    return Path("runs") / f"{cfg.objective.method}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"


def _write(path: Path, text: str, keep: bool) -> None:
    """``text`` to ``path``, unless ``keep`` and the file is there already."""
    if not (keep and path.exists()):
        path.write_text(text)


def _record_resume(run_dir: Path, record: dict) -> None:
    """Append ``record`` to the run's ``resumes.json`` (a list, rewritten whole: a crash keeps the old one)."""
    path = run_dir / "resumes.json"
    records = json.loads(path.read_text()) if path.is_file() else []
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps([*records, record], indent=2) + "\n")
    os.replace(tmp, path)


def train(cfg: TrainConfig, resume: str | None = None, env: VecEnv | None = None,
          given: Collection[str] | None = None, verbose: bool = False) -> Path:
    """Train (or resume) a run; returns its run directory.

    ``env=None`` builds the ANYmal-C env of ``cfg`` (its variant applied, see :func:`variant_env`); a
    given ``env`` (e.g. :class:`csd.pointmass.PointMassEnv`) is used as it is. Under torchrun
    (WORLD_SIZE > 1) every rank trains its own worlds with seed ``cfg.seed + RANK``; rank 0 writes.

    ``resume``: a checkpoint, read and checked before anything is built; ``cfg`` must be its run's config
    but for the :data:`RESUMABLE` fields (:func:`resumed_config`), and the run directory is the
    checkpoint's unless ``cfg.run_dir`` names one. ``given``: the fields (dotted paths) the user set, which
    the quick CPU run of ``device="auto"`` keeps (``None``: those that differ from the defaults).
    ``verbose``: rsl-rl's description of the networks on stdout too (it always goes to ``networks.txt``).
    """
    rank = int(os.getenv("RANK", "0"))
    world_size = int(os.getenv("WORLD_SIZE", "1"))
    local_rank = int(os.getenv("LOCAL_RANK", "0")) if world_size > 1 else 0
    cfg, device = _resolve_device(cfg, local_rank, given, quick=resume is None)
    cfg = dataclasses.replace(cfg, env=variant_env(cfg.env, cfg.variant))
    if env is not None:
        # The config describes the run's env truthfully, so that its checkpoints rebuild that env.
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(
            cfg.env, num_envs=env.num_envs, episode_length=int(env.max_episode_length)))
    loaded = None
    if resume is not None:
        loaded = read_checkpoint(resume, resumable=True, map_location=device)
        stored = run_config(loaded, resume)
        cfg = resumed_config(stored, cfg, resume)
    seed = cfg.seed + rank
    run_dir = _run_dir(cfg, resume)
    if resume is not None and not cfg.run_dir:
        cfg = dataclasses.replace(cfg, run_dir=stored.run_dir)  # the config as the run's start wrote it
    if resume is None and rank == 0 and any(run_dir.glob("model_*.pt")):
        raise ValueError(f"run directory {run_dir} already holds checkpoints; resume from one or choose another run_dir")
    if rank == 0:
        writable_folder(run_dir, "TrainConfig.run_dir", create=False)
    torch.manual_seed(seed)
    if env is None:
        kind, settings = env_of(loaded) if loaded is not None else (ANYMAL, {})
        env = build_env(dataclasses.replace(cfg, seed=seed), device, kind, settings)
    sampler = SkillSampler.of(skill_prior(cfg.skill, cfg.objective.method), seed, env.device)
    env.set_skill_sampler(sampler)
    networks = io.StringIO()
    with contextlib.redirect_stdout(networks):  # rsl-rl prints the networks as it builds them
        runner = SkillRunner(env, cfg, run_dir, device, sampler)
    if verbose and rank == 0:
        print(networks.getvalue(), end="")
    try:
        if resume is not None:
            runner.load(resume, loaded=loaded)
        remaining = cfg.iterations - runner.current_learning_iteration
        if runner.run_dir is not None:
            writable_folder(run_dir, "TrainConfig.run_dir")
            resumed = resume is not None
            _write(run_dir / "config.json", json.dumps(to_dict(cfg), indent=2) + "\n", keep=resumed)
            _write(run_dir / "git.json", json.dumps(git_revision(), indent=2) + "\n", keep=resumed)
            _write(run_dir / "networks.txt", networks.getvalue(), keep=resumed)
            if resumed and remaining > 0:
                changed = {path: [was, now] for path, was, now in differences(stored, cfg) if path != "run_dir"}
                _record_resume(run_dir, {
                    "time": datetime.now().isoformat(timespec="seconds"), "checkpoint": str(Path(resume).resolve()),
                    "from_iteration": runner.current_learning_iteration, "to_iteration": cfg.iterations,
                    "device": device, "changed": changed, "git": git_revision(),
                })
        # A resume that restored the env's state continues its episodes; any other start begins them all at once.
        fresh_episodes = resume is None or "env_state" not in loaded
        if remaining > 0:
            runner.learn(remaining, init_at_random_ep_len=cfg.random_episode_start and fresh_episodes)
        elif rank == 0:
            print(f"nothing to do: the checkpoint already has {runner.current_learning_iteration} of {cfg.iterations} iterations")
    finally:
        if runner.owns_process_group:
            torch.distributed.destroy_process_group()
    return run_dir
