"""rsl-rl PPO with a skill-discovery reward, plugged in the way rsl-rl plugs in RND.

:class:`SkillPPO` subclasses :class:`rsl_rl.algorithms.PPO` and adds, like
``rsl_rl.extensions.RandomNetworkDistillation``, its own module (the encoder φ and the Lagrange
multiplier λ), optimisers and state dict:

* ``process_env_step``: keeps s_{t+1} (``extras["next_state"]``, the successor before any reset) in
  the module's own buffer; s_t and z are the ``state`` and ``skill`` groups already in rsl-rl's rollout
  storage. The env's reward (already weighted) is stored as rsl-rl stores it.
* ``compute_returns``: r_int from (s_t, s_{t+1}, z) for the whole rollout in one batched pass of φ,
  added to the stored reward as ``intrinsic_weight · r_int``, then rsl-rl's returns. φ does not change
  during a rollout, so this is the reward a pass per step would give (up to the order of two float
  additions: rsl-rl adds the time-out bootstrap γ·V to the stored reward first), in one pass instead
  of one per step.
* ``update``: the PPO update, then the encoder update on the same rollout
  (:class:`csd.learn.encoder_update.EncoderUpdate`).
* ``save`` / ``load``: the encoder, its optimiser, λ and λ's optimiser travel with the checkpoint.

A non-finite loss raises :class:`FloatingPointError` out of ``update``, before the runner could
checkpoint the poisoned weights.

Two learning paths with the same maths, chosen by ``fast_update`` (:class:`csd.config.PPOConfig`):

* stock: rsl-rl's ``PPO.update`` and a plain encoder loop (one host sync per mini-batch);
* fast (:class:`csd.learn.policy_update.FastPolicyUpdate` and the encoder update's fast path, both built from
  :mod:`csd.learn.sync_free`): losses summed on the device and read once, at the end of the update (the
  rollout's rewards are read once at its start), the adaptive learning
  rate decided on the device, fused Adam, and on CUDA each mini-batch step replayed as a CUDA graph and
  the encoder update on a second stream beside the PPO update. The actor's forward in the update does not draw the discarded action sample rsl-rl draws, so
  the random stream after an update differs from the stock path's (the maths does not). It covers
  rsl-rl's feed-forward ``MLPModel`` actor/critic with Adam; with multi-GPU training (gradients
  all-reduced per mini-batch), RND, symmetry, mixed precision or per-mini-batch advantage
  normalisation it falls back to the stock path and says why in ``fast_update_fallback``. The encoder
  steps of ASE, CASSI, DOMiNiC and of spectral normalisation are not captured (``Objective.graphable``):
  they run eagerly on the fast path, beside a graphed PPO update, and not on a stream of their own.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.models import MLPModel
from rsl_rl.modules import GaussianDistribution
from rsl_rl.storage import RolloutStorage

from csd.config import ObjectiveConfig, SkillConfig, from_dict
from csd.learn.encoder_update import EncoderUpdate
from csd.learn.objectives import LagrangeMultiplier, make_objective, skill_prior
from csd.learn.policy_update import FastPolicyUpdate
from csd.learn.sync_free import fused_adam, make_fused, plain_optimizer_state
from csd.timing import StageTimer, untimed

_GROUPS = ("policy", "critic", "state", "skill")
MEAN_LR = "learning_rate_mean"
"""Loss-dict key: the mean learning rate of an update's mini-batch steps (the adaptive schedule's last
value alone says little: within one update it can climb from its floor and fall back)."""
_T = TypeVar("_T")


class SyncFreeGaussian(GaussianDistribution):
    """rsl-rl's Gaussian action distribution (same parameters, state dict and export), sampled as
    μ + σ·ε with ε ~ N(0, 1) on the device.

    rsl-rl samples with ``torch.normal(μ, σ)``, and torch checks a tensor σ ≥ 0 there with a
    device→host read on every call: one host sync per env step in the rollout loop, which stalls the
    host until the GPU has finished the previous step instead of letting it queue the next one. σ is
    clamped to at least 1e-6 by ``update``, so that check can never fail here.
    """

    def sample(self) -> torch.Tensor:
        dist = self._distribution
        with torch.no_grad():
            return torch.addcmul(dist.loc, dist.scale, torch.randn_like(dist.loc))


@contextmanager
def _matmul_precision(tf32: bool) -> Iterator[None]:
    """cuBLAS FP32 matmuls as TF32 (``tf32``) or as torch's process setting, for the block only.

    A CUDA graph captured inside keeps the kernels chosen at capture, so its replays (also inside) agree.
    """
    if not tf32:
        yield
        return
    matmul = torch.backends.cuda.matmul
    before = matmul.fp32_precision
    matmul.fp32_precision = "tf32"
    try:
        yield
    finally:
        matmul.fp32_precision = before


class SkillPPO(PPO):
    """PPO whose reward adds the intrinsic reward of a skill-discovery objective.

    Args:
        actor, critic, storage: as for :class:`rsl_rl.algorithms.PPO` (built by ``construct_algorithm``).
        skill_cfg: ``{"skill": SkillConfig dict, "objective": ObjectiveConfig dict, "episode_length": N,
            "encoder_columns": [start, stop] or None}`` (the state columns the encoder reads, ``None``: all; an
            absent key reads as ``None``); see :func:`train.skill_runner.rsl_rl_cfg`.
        fast_update: take the fast learning path where it applies (see the module docstring). On CUDA
            its mini-batch steps replay as CUDA graphs, and the encoder update runs on a second CUDA
            stream while the PPO update runs (the two read the rollout and write disjoint state; the host
            queues both updates' replays in well under their GPU time, so they can share the GPU).
        tf32_updates: run the PPO and encoder updates' FP32 matmuls on TF32 tensor cores, as Orbit's and
            Isaac Lab's rsl-rl training scripts do for the whole process (rsl-rl alone keeps torch's
            FP32); the rollout's forward passes stay FP32. CUDA only: elsewhere it changes nothing.
        device, multi_gpu_cfg, **ppo_kwargs: passed on to PPO.

    Attributes:
        fast_update: whether the fast path is taken; ``fast_update_fallback`` lists why not when it was
            asked for. ``update_path`` says whether its mini-batch steps replay as CUDA graphs.
        encoder_update: trains φ and λ (:class:`csd.learn.encoder_update.EncoderUpdate`); ``policy_update``, on
            the fast path only, is its PPO update (:class:`csd.learn.policy_update.FastPolicyUpdate`).
        stage_timer: called as ``with stage_timer(name):`` around ``"encoder_reward"`` (in
            ``compute_returns``), ``"ppo_update"`` and ``"encoder_update"`` (in ``update``); a no-op
            unless a profiler installs its own.
    """

    def __init__(
        self,
        actor: MLPModel,
        critic: MLPModel,
        storage: RolloutStorage,
        skill_cfg: dict,
        fast_update: bool = True,
        tf32_updates: bool = True,
        device: str = "cpu",
        multi_gpu_cfg: dict | None = None,
        **ppo_kwargs,
    ) -> None:
        super().__init__(actor, critic, storage, device=device, multi_gpu_cfg=multi_gpu_cfg, **ppo_kwargs)
        unknown = set(skill_cfg) - {"skill", "objective", "episode_length", "encoder_columns"}
        if unknown:
            raise ValueError(f"SkillPPO.skill_cfg: unknown key(s) {sorted(unknown)}")
        self.skill_config: SkillConfig = from_dict(SkillConfig, skill_cfg["skill"], "skill_cfg.skill")
        self.objective_config: ObjectiveConfig = from_dict(ObjectiveConfig, skill_cfg["objective"], "skill_cfg.objective")
        obs = storage.observations
        missing = [g for g in _GROUPS if g not in obs.keys()]
        if missing:
            raise ValueError(f"the env's observations lack the group(s) {missing}; the skill contract needs {list(_GROUPS)}")
        state_dim, skill_dim = obs["state"].shape[-1], obs["skill"].shape[-1]
        self.skill_prior = prior = skill_prior(self.skill_config, self.objective_config.method)
        if skill_dim != prior.width:
            field = "num_skills" if prior.discrete else "skill_dim"
            raise ValueError(
                f"the env's 'skill' group has width {skill_dim}, but SkillConfig.{field} is {prior.width}"
            )
        self.objective = make_objective(self.objective_config, int(skill_cfg["episode_length"]))
        columns = skill_cfg.get("encoder_columns")
        self.encoder = self.objective.build_encoder(state_dim, skill_dim, self.skill_config,
                                                    None if columns is None else tuple(columns), device)
        self.lagrange = LagrangeMultiplier(self.objective_config.lambda_init, self.objective_config.lambda_lr, device)
        self.encoder_update = EncoderUpdate(self.objective, self.objective_config, self.encoder, self.lagrange, state_dim,
                                            device, self.gpu_world_size if self.is_multi_gpu else 1,
                                            self.grad_reduce_bucket_mb)
        # s_{t+1} per rollout step, float (T, N, S); allocated outside inference mode so it can feed autograd.
        self.next_states = torch.zeros(storage.num_transitions_per_env, storage.num_envs, state_dim, device=device)
        # The rollout's (mean intrinsic reward, sum over its steps of the mean extrinsic reward), on the device.
        self._reward_sums = torch.zeros(2, device=device)
        # φ's smallest fraction of live hidden units on the rollout's transitions (``live_units``).
        self._live_units = torch.ones(1, device=device)
        # The env's reward per rollout step (T, N, 1), kept apart from the time-out bootstrap rsl-rl adds to it.
        self._extrinsic = (torch.zeros(storage.num_transitions_per_env, storage.num_envs, 1, device=device)
                           if self.objective_config.positive_rewards else None)
        self.stage_timer: StageTimer = untimed
        self.tf32_updates = tf32_updates
        self.fast_update_fallback = self._fast_path_obstacles() if fast_update else ["not asked for"]
        self.fast_update = not self.fast_update_fallback
        # The encoder update's own stream (None: after the PPO update, on the current stream).
        self._encoder_stream: torch.cuda.Stream | None = None
        if self.fast_update:
            graph = torch.device(device).type == "cuda"
            self._init_fast_path(graph)
            if graph and self.objective.graphable:
                self._encoder_stream = torch.cuda.Stream(device=device)

    def _fast_path_obstacles(self) -> list[str]:
        """Why the fast path cannot reproduce the stock update here (empty when it can)."""
        reasons = []
        if self.is_multi_gpu:
            reasons.append("multi-GPU training (gradients are all-reduced per mini-batch on the stock path)")
        if self.rnd is not None:
            reasons.append("RND")
        if self.symmetry is not None:
            reasons.append("symmetry augmentation")
        if self.use_mixed_precision:
            reasons.append("mixed precision")
        if self.normalize_advantage_per_mini_batch:
            reasons.append("per-mini-batch advantage normalisation")
        for name, model in (("actor", self._raw_actor), ("critic", self._raw_critic)):
            if type(model) is not MLPModel:
                reasons.append(f"the {name} is a {type(model).__name__}, not rsl-rl's feed-forward MLPModel")
        if type(self._raw_actor) is MLPModel and self._raw_actor.distribution is None:
            reasons.append("the actor has no output distribution")
        if type(self._raw_critic) is MLPModel and self._raw_critic.distribution is not None:
            reasons.append("the critic has an output distribution")
        if type(self.optimizer) is not torch.optim.Adam:
            reasons.append(f"the optimizer is {type(self.optimizer).__name__}, not Adam")
        return reasons

    def _init_fast_path(self, graph: bool) -> None:
        lr = torch.tensor(self.learning_rate, dtype=torch.float32, device=self.device)
        self._capturable = graph
        self.optimizer = fused_adam(self.optimizer.param_groups[0]["params"], lr, graph, like=self.optimizer)
        self.policy_update = FastPolicyUpdate(self, lr, graph)
        self.encoder_update.make_fast(graph)

    # ----------------------------------------------------------------------------------------------
    # Collection

    def process_env_step(self, obs, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        if "next_state" not in extras:
            raise KeyError("the env's extras lack 'next_state' (s_{t+1} before any reset), which the encoder needs")
        self.next_states[self.storage.step].copy_(extras["next_state"].to(self.device))
        self._reward_sums[1] += rewards.mean()
        if self._extrinsic is not None:
            self._extrinsic[self.storage.step].copy_(rewards.view(-1, 1))
        super().process_env_step(obs, rewards, dones, extras)

    def compute_returns(self, obs) -> None:
        st = self.storage
        steps = st.step
        with self.stage_timer("encoder_reward"):
            states = st.observations["state"][:steps].flatten(0, 1)
            skills = st.observations["skill"][:steps].flatten(0, 1)
            next_states = self.next_states[:steps].flatten(0, 1)
            intrinsic = self.objective.intrinsic_reward(self.objective.embed(self.encoder, states, next_states), skills)
            intrinsic = self.objective_config.intrinsic_weight * intrinsic.view(steps, -1, 1)
            if self._extrinsic is None:
                st.rewards[:steps] += intrinsic
            else:
                # legged_gym's only_positive_rewards on the step's reward; the time-out bootstrap stays as it is.
                extrinsic = self._extrinsic[:steps]
                st.rewards[:steps] += (extrinsic + intrinsic).clamp(min=0.0) - extrinsic
            self._reward_sums[0] = intrinsic.mean()
            self._live_units[0] = self.encoder.live_units(states, next_states)
        super().compute_returns(obs)

    # ----------------------------------------------------------------------------------------------
    # Learning

    def update(self) -> dict[str, float]:
        steps = self.storage.step
        # Views of this rollout; the PPO update only rewinds the storage cursor, it does not overwrite them.
        states = self.storage.observations["state"].flatten(0, 1)
        skills = self.storage.observations["skill"].flatten(0, 1)
        next_states = self.next_states.flatten(0, 1)
        finite = torch.isfinite(self.storage.rewards[:steps]).all().float().view(1)
        intrinsic, extrinsic_sum, live_units, rewards_finite = torch.cat((self._reward_sums, self._live_units,
                                                                          finite)).tolist()
        extrinsic = extrinsic_sum / max(steps, 1)
        self._reward_sums.zero_()
        if not rewards_finite:
            raise FloatingPointError(
                "the rollout's rewards are not finite (the env's reward, extras['next_state'] or φ); "
                "refusing to update (nothing was saved)"
            )
        with _matmul_precision(self.tf32_updates):
            if self.fast_update:
                loss_dict = self._update_fast(states, next_states, skills)
            else:
                loss_dict = self._update_stock(states, next_states, skills)
        loss_dict["weighted_intrinsic_reward"], loss_dict["extrinsic_reward"] = intrinsic, extrinsic
        loss_dict["encoder_live_units"] = live_units
        return loss_dict

    def _update_stock(self, states: torch.Tensor, next_states: torch.Tensor, skills: torch.Tensor) -> dict[str, float]:
        lrs: list[float] = []
        hook = self.optimizer.register_step_pre_hook(lambda opt, *_: lrs.append(opt.param_groups[0]["lr"]))
        try:
            with self.stage_timer("ppo_update"):
                loss_dict = self._guard_policy_update(super().update)
        finally:
            hook.remove()
        self._check_policy_losses(loss_dict)
        loss_dict[MEAN_LR] = sum(lrs) / len(lrs)
        with self.stage_timer("encoder_update"):
            loss_dict |= self.encoder_update.run(states, next_states, skills)
        return loss_dict

    def _update_fast(self, states: torch.Tensor, next_states: torch.Tensor, skills: torch.Tensor) -> dict[str, float]:
        policy, encoder = self._queue_updates_fast(states, next_states, skills)
        # rsl-rl's normaliser update makes ``torch.tensor(n, device=...)``, a blocking host→device copy
        # (pytorch/pytorch#120996). After both updates are queued, the host waits there for both; before
        # the encoder update, it would hold that update back until the PPO update had run.
        self.policy_update.finish()
        # The update's closing read (docs/ARCHITECTURE.md, "Host reads").
        values = torch.cat((policy, self.policy_update.lr.view(1), encoder, self.lagrange.value.view(1))).tolist()
        loss_dict = dict(zip(("value", "surrogate", "entropy"), values[:3]))
        self.learning_rate = values[4]
        self._check_policy_losses(loss_dict)
        loss_dict[MEAN_LR] = values[3]
        return loss_dict | self.encoder_update.logs(values[5:-1], values[-1])

    def _queue_updates_fast(self, states: torch.Tensor, next_states: torch.Tensor,
                            skills: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both updates queued without a host sync: the mean (value, surrogate, entropy) losses with the mean
        learning rate, and the encoder update's means, as device tensors."""
        side = self._encoder_stream
        if side is not None:
            current = torch.cuda.current_stream(self.device)
            rollout_ready = torch.cuda.Event()
            rollout_ready.record(current)
        with self.stage_timer("ppo_update"):
            policy = self._guard_policy_update(self.policy_update.queue)
        with self.stage_timer("encoder_update"):
            if side is None:
                encoder = self.encoder_update.queue(states, next_states, skills)
            else:
                # Queued after the PPO update on the host, so the random draws keep the stock path's order,
                # but waiting on the GPU only for the rollout, not for the PPO update.
                side.wait_event(rollout_ready)
                with torch.cuda.stream(side):
                    encoder = self.encoder_update.queue(states, next_states, skills)
                current.wait_stream(side)
                encoder.record_stream(current)
        return policy, encoder

    def _guard_policy_update(self, update: Callable[[], _T]) -> _T:
        try:
            return update()
        except RuntimeError as e:
            if not all(bool(torch.isfinite(p).all()) for p in self.optimizer.param_groups[0]["params"]):
                raise FloatingPointError("the PPO update made the actor/critic weights not finite") from e
            raise

    @staticmethod
    def _check_policy_losses(loss_dict: dict[str, float]) -> None:
        for name, value in loss_dict.items():
            if not math.isfinite(value):
                raise FloatingPointError(f"PPO {name} loss is {value}; refusing to continue (nothing was saved)")

    # ----------------------------------------------------------------------------------------------
    # Modes, checkpoints, distribution

    @property
    def update_path(self) -> str:
        """``"stock"``, ``"fast"``, or ``"fast, graphed"`` once both updates' mini-batch steps replay as
        CUDA graphs (a step that could not be captured runs eagerly, with a warning); ``", overlapped"``
        is added where the encoder update runs on its own stream, ``", tf32"`` where the updates' matmuls
        run as TF32 (on CUDA)."""
        if not self.fast_update:
            path = "stock"
        elif self.policy_update.minibatch.graphed and self.encoder_update.graphed:
            path = "fast, graphed" + (", overlapped" if self._encoder_stream is not None else "")
        else:
            path = "fast"
        tf32 = self.tf32_updates and torch.device(self.device).type == "cuda"
        return path + (", tf32" if tf32 else "")

    def train_mode(self) -> None:
        super().train_mode()
        self.encoder.train()

    def eval_mode(self) -> None:
        super().eval_mode()
        self.encoder.eval()

    def save(self) -> dict:
        """As PPO's, plus the encoder, λ and their optimisers; optimiser states in the stock Adam layout."""
        saved = super().save()
        saved["optimizer_state_dict"] = plain_optimizer_state(saved["optimizer_state_dict"])
        saved["encoder_state_dict"] = self.encoder.state_dict()
        saved["encoder_optimizer_state_dict"] = plain_optimizer_state(self.encoder_update.optimizer.state_dict())
        saved["lagrange_state_dict"] = self.lagrange.state_dict()
        saved["lagrange_optimizer_state_dict"] = plain_optimizer_state(self.lagrange.optimizer.state_dict())
        return saved

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        """As PPO's, plus ``load_cfg["encoder"]`` (encoder and λ; their optimisers with ``"optimizer"``)."""
        load_iteration = super().load(loaded_dict, load_cfg, strict)
        if load_cfg is None or load_cfg.get("encoder"):
            self.encoder.load_state_dict(loaded_dict["encoder_state_dict"], strict=strict)
            self.lagrange.load_state_dict(loaded_dict["lagrange_state_dict"], strict=strict)
            if load_cfg is None or load_cfg.get("optimizer"):
                self.encoder_update.optimizer.load_state_dict(loaded_dict["encoder_optimizer_state_dict"])
                self.lagrange.optimizer.load_state_dict(loaded_dict["lagrange_optimizer_state_dict"])
        if self.fast_update:
            self.learning_rate = float(self.learning_rate)
            self.policy_update.lr.fill_(self.learning_rate)
            make_fused(self.optimizer, self._capturable, lr=self.policy_update.lr)
            make_fused(self.encoder_update.optimizer, self._capturable)
            make_fused(self.lagrange.optimizer, self._capturable)
            # Loading replaced the optimiser state tensors the captured graphs read.
            self.policy_update.minibatch.reset()
            self.encoder_update.minibatch.reset()
        return load_iteration

    def broadcast_parameters(self) -> None:
        super().broadcast_parameters()
        for tensor in [*self.encoder.state_dict().values(), self.lagrange.log_lambda.data]:
            torch.distributed.broadcast(tensor, src=0)
