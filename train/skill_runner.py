"""The training runner: an rsl-rl ``OnPolicyRunner`` around :class:`csd.learn.skill_ppo.SkillPPO`: its training loop,
TensorBoard scalars and checkpoints (what :func:`train.runner.train` runs)."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import os
import time
from pathlib import Path
from typing import Any

import torch
from rsl_rl.runners import OnPolicyRunner
from tqdm import tqdm

from csd.config import TrainConfig, to_dict
from csd.env.contract import SkillEnv
from csd.env.registry import DEFAULT_KIND, build_env
from csd.env.skills import SkillSampler
from csd.learn.encoder import encoder_columns
from csd.learn.encoder_update import ENCODER_LOGS
from csd.learn.objectives import skill_prior
from csd.learn.skill_ppo import SkillPPO
from csd.timing import StageTimer, untimed
from train import run_dir as rd
from train.checkpoint import SIGNATURE_DEFAULTS, read_checkpoint
from train.episodes import EpisodeStats
from train.signals import Stopped, StopSignals


def rsl_rl_cfg(cfg: TrainConfig, episode_length: int, encoder_columns: tuple[int, int] | None = None) -> dict:
    """The rsl-rl runner configuration of a training config (a fresh dict; rsl-rl mutates parts of it);
    ``encoder_columns``: the state columns the encoder reads (:func:`csd.learn.encoder.encoder_columns`), ``None``: all.

    Keys: ``num_steps_per_env``, ``save_interval``, ``obs_groups`` (actor ← policy, critic ← critic),
    ``check_for_nan``, ``algorithm`` (``class_name`` = :class:`csd.learn.skill_ppo.SkillPPO`, the PPO table of
    :class:`csd.config.PPOConfig`, its learning-path switches and ``skill_cfg``), ``actor`` and ``critic`` (rsl-rl ``MLPModel``,
    ELU, the Gaussian action distribution on the actor, sampled without a host sync: :class:`csd.learn.skill_ppo.SyncFreeGaussian`).
    """
    p = cfg.ppo
    return {
        "num_steps_per_env": p.num_steps_per_env,
        "save_interval": cfg.save_interval,
        "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
        "check_for_nan": True,
        "algorithm": {
            "class_name": "csd.learn.skill_ppo:SkillPPO",
            "num_learning_epochs": p.num_learning_epochs,
            "num_mini_batches": p.num_mini_batches,
            "clip_param": p.clip_param,
            "gamma": p.gamma,
            "lam": p.lam,
            "value_loss_coef": p.value_loss_coef,
            "entropy_coef": p.entropy_coef,
            "learning_rate": p.learning_rate,
            "max_grad_norm": p.max_grad_norm,
            "use_clipped_value_loss": p.use_clipped_value_loss,
            "schedule": p.schedule,
            "desired_kl": p.desired_kl,
            "fast_update": p.fast_update,
            "tf32_updates": p.tf32_updates,
            "skill_cfg": {"skill": to_dict(cfg.skill), "objective": to_dict(cfg.objective), "episode_length": episode_length,
                          "encoder_columns": None if encoder_columns is None else list(encoder_columns)},
        },
        "actor": {
            "class_name": "rsl_rl.models:MLPModel",
            "hidden_dims": list(p.actor_hidden),
            "activation": "elu",
            "obs_normalization": p.obs_normalization,
            "distribution_cfg": {
                "class_name": "csd.learn.skill_ppo:SyncFreeGaussian",
                "init_std": p.init_noise_std,
                "std_type": "scalar",
            },
        },
        "critic": {
            "class_name": "rsl_rl.models:MLPModel",
            "hidden_dims": list(p.critic_hidden),
            "activation": "elu",
            "obs_normalization": p.obs_normalization,
        },
    }


class SkillRunner(OnPolicyRunner):
    """OnPolicyRunner for :class:`SkillPPO`: tqdm, TensorBoard, csd checkpoints, gloo on CPU.

    Args:
        env: an env that honours the skill contract (docs/ARCHITECTURE.md) and that ``cfg`` describes.
        cfg: the resolved training config (:func:`csd.config.resolve`); the learner runs on ``cfg.device``.
        run_dir: where TensorBoard and checkpoints go; ``None`` writes nothing (non-zero ranks, evaluation).
        skill_sampler: the env's skill hook; its generator travels with checkpoints.
    """

    alg: SkillPPO
    clock = staticmethod(time.monotonic)  # the wall clock max_minutes is measured by
    networks: str = ""
    """rsl-rl's description of the networks, where :func:`build_run` kept it."""
    clips = None
    """What films the policy after an iteration (``after(iteration, writer)``; :class:`train.play.clips.TrainingClips`
    with ``--video-interval``), between iterations, outside their timing."""

    def __init__(self, env: SkillEnv, cfg: TrainConfig, run_dir: Path | None,
                 skill_sampler: SkillSampler | None = None) -> None:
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
        columns = encoder_columns(cfg.skill.encoder_input, env.base_position, env.base_velocity)
        super().__init__(env, rsl_rl_cfg(cfg, cfg.env.episode_length, columns), log_dir=None, device=cfg.device)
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
        stop = StopSignals()
        stop.install()
        # A leaky-ReLU layer that fires nowhere is linear, not constant: only a ReLU φ is dead then.
        phi_dead, relu = False, self.train_config.skill.encoder_activation == "relu"
        try:
            for it in range(start, end):
                t0 = time.perf_counter()
                episodes = EpisodeStats()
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
                postfix = {"sps": f"{sps:.0f}", "w·r_int": f"{loss_dict['weighted_intrinsic_reward']:.3g}",
                           "r_ext": f"{loss_dict['extrinsic_reward']:.3g}"}
                if rd.CURVE_TAGS[0] in episode_means:
                    postfix["dist"] = f"{episode_means[rd.CURVE_TAGS[0]]:.2f}"
                bar.set_postfix(postfix, refresh=False)
                bar.update(1)
                if not phi_dead and relu and loss_dict.get("encoder_live_units") == 0.0:
                    phi_dead = True
                    bar.write(f"iteration {it}: φ is constant on the rollout (no unit of one of its hidden layers "
                              "fires) and, with ReLU, passes no gradient: it will not learn again, and r_int no "
                              "longer depends on the motion (--encoder-activation lrelu)")
                if self.run_dir is not None and self.current_learning_iteration % save_interval == 0:
                    self._checkpoint()
                if self.clips is not None:
                    self.clips.after(self.current_learning_iteration, writer)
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
        skill_keys = ("weighted_intrinsic_reward", "extrinsic_reward", "encoder_live_units", *ENCODER_LOGS,
                      "skill_error_ratio", "lambda")
        for key, value in loss_dict.items():
            writer.add_scalar(f"{'Skill' if key in skill_keys else 'Loss'}/{key}", value, it)
        writer.add_scalar("Loss/learning_rate", self.alg.learning_rate, it)
        writer.add_scalar("Policy/mean_std", self.alg.get_policy().output_std.mean().item(), it)
        writer.add_scalar(rd.ITERATION_TAG, sps, it)
        for tag, seconds in zip(rd.TIME_TAGS, (collect_s, learn_s)):
            writer.add_scalar(tag, seconds, it)
        for key, value in episode_means.items():
            writer.add_scalar(key, value, it)

    # ----------------------------------------------------------------------------------------------
    # Checkpoints

    def checkpoint_path(self, iteration: int) -> Path:
        if self.run_dir is None:
            raise ValueError("this runner has no run directory to checkpoint into")
        return rd.checkpoint(self.run_dir, iteration)

    def _checkpoint(self) -> Path:
        """Save the current iteration's checkpoint, then drop the oldest beyond ``keep_checkpoints``."""
        path = self.checkpoint_path(self.current_learning_iteration)
        self.save(path)
        keep = self.train_config.keep_checkpoints
        if keep > 0:
            # By age, not iteration: a run resumed from an earlier checkpoint keeps what it writes itself.
            saved = sorted(rd.checkpoints(self.run_dir), key=lambda p: p.stat().st_mtime_ns)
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
            "encoder_activation": c.skill.encoder_activation,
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


def build_run(cfg: TrainConfig, run_dir: Path | None = None, env: SkillEnv | None = None, kind: str = DEFAULT_KIND,
              settings: dict[str, Any] | None = None, seed: int | None = None) -> SkillRunner:
    """The run of the resolved config ``cfg`` (:func:`csd.config.resolve`: on ``cfg.device``), as ``csd train``,
    ``csd profile``, ``csd eval``, ``csd play`` and the tests build it: torch seeded with ``seed`` (default
    ``cfg.seed``), the env (``env``, once ``cfg`` is known to describe it: its worlds and episode length; else a new
    one of ``kind`` with ``settings``, its reset randomisation seeded alike), its skill sampler of the run's prior
    (seeded alike) and the runner (``run_dir``: where it writes; ``None``: nowhere). rsl-rl's description of the
    networks goes to ``runner.networks``, not stdout.
    """
    if cfg.device == "auto":
        raise ValueError("build_run takes a resolved config (csd.config.resolve), not TrainConfig.device 'auto'")
    if env is not None:
        ran = {"num_envs": int(env.num_envs), "episode_length": int(env.max_episode_length)}
        said = {name: getattr(cfg.env, name) for name in ran}
        if said != ran:
            raise ValueError("the config does not describe the env it is handed: "
                             + ", ".join(f"env.{k} {said[k]}, the env's {ran[k]}" for k in ran if said[k] != ran[k]))
    seed = cfg.seed if seed is None else seed
    prior = skill_prior(cfg.skill, cfg.objective.method)
    torch.manual_seed(seed)
    if env is None:
        env = build_env(dataclasses.replace(cfg, seed=seed), cfg.device, prior.width, kind, settings)
    sampler = SkillSampler.of(prior, seed, env.device)
    env.set_skill_hook(sampler)
    networks = io.StringIO()
    with contextlib.redirect_stdout(networks):  # rsl-rl prints the networks as it builds them
        runner = SkillRunner(env, cfg, run_dir, sampler)
    runner.networks = networks.getvalue()
    return runner
