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
* ``update``: the PPO update, then ``encoder_epochs × encoder_mini_batches`` encoder steps on the same
  rollout, each followed by a dual step on λ where the method has one, and the method's own update
  (DOMiNiC's successor features) (see :mod:`csd.objectives`).
* ``save`` / ``load``: the encoder, its optimiser, λ and λ's optimiser travel with the checkpoint.

A non-finite loss raises :class:`FloatingPointError` out of ``update``, before the runner could
checkpoint the poisoned weights.

Two learning paths with the same maths, chosen by ``fast_update`` (:class:`csd.config.PPOConfig`):

* stock: rsl-rl's ``PPO.update`` and a plain encoder loop (one host sync per mini-batch);
* fast (:mod:`csd.fast_update`): losses summed on the device and read once per update, the adaptive
  learning rate decided on the device, fused Adam, and on CUDA each mini-batch step replayed as a CUDA
  graph. The actor's forward in the update does not draw the discarded action sample rsl-rl draws, so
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
from rsl_rl.utils import reduce_gradients_in_buckets
from torch import nn

from csd.config import ObjectiveConfig, SkillConfig, TrainConfig, from_dict, to_dict
from csd.fast_update import (MiniBatchStep, adaptive_learning_rate, fused_adam, make_fused, mlp_forward,
                             plain_optimizer_state)
from csd.objectives import LagrangeMultiplier, make_objective, skill_prior
from csd.timing import StageTimer, untimed

_GROUPS = ("policy", "critic", "state", "skill")
_ENCODER_LOGS = ("encoder", "encoder_objective", "constraint", "constraint_violation", "skill_error")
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
        skill_cfg: ``{"skill": SkillConfig dict, "objective": ObjectiveConfig dict, "episode_length": N}``
            (see :func:`rsl_rl_cfg`).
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
        self.encoder_optimizer = torch.optim.Adam(self.encoder.parameters(), lr=self.objective_config.encoder_lr)
        self.lagrange = LagrangeMultiplier(self.objective_config.lambda_init, self.objective_config.lambda_lr, device)
        # s_{t+1} per rollout step, float (T, N, S); allocated outside inference mode so it can feed autograd.
        self.next_states = torch.zeros(storage.num_transitions_per_env, storage.num_envs, state_dim, device=device)
        # The rollout's (mean intrinsic reward, sum over its steps of the mean extrinsic reward), on the device.
        self._reward_sums = torch.zeros(2, device=device)
        self._state_dim = state_dim
        # Device sums over an encoder update's mini-batches: _ENCODER_LOGS.
        self._encoder_sums = torch.zeros(len(_ENCODER_LOGS), device=device)
        self.stage_timer: StageTimer = untimed
        self.tf32_updates = tf32_updates
        self.fast_update_fallback = self._fast_path_obstacles() if fast_update else ["not asked for"]
        self.fast_update = not self.fast_update_fallback
        # The encoder update's own stream (None: after the PPO update, on the current stream).
        self._encoder_stream: torch.cuda.Stream | None = None
        if self.fast_update:
            graph = torch.device(device).type == "cuda"
            self._init_fast_path(state_dim, graph)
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

    def _init_fast_path(self, state_dim: int, graph: bool) -> None:
        cfg = self.objective_config
        # The adaptive learning rate, float32 scalar on the device (the fused CUDA kernel reads it there).
        self._lr = torch.tensor(self.learning_rate, dtype=torch.float32, device=self.device)
        self._capturable = graph
        policy_params = self.optimizer.param_groups[0]["params"]
        self.optimizer = fused_adam(policy_params, self._lr, graph, like=self.optimizer)
        self.encoder_optimizer = fused_adam(self.encoder.parameters(), cfg.encoder_lr, graph)
        # λ's own optimiser, replaced by a fused one: its step is part of the encoder's mini-batch step.
        self.lagrange.optimizer = fused_adam([self.lagrange.log_lambda], cfg.lambda_lr, graph)
        # Device sums over the update's mini-batches: (value, surrogate, entropy).
        self._policy_sums = torch.zeros(3, device=self.device)
        # Column layout of the policy update's (B, F) data: (start, stop, per-sample shape) per field.
        self._policy_layout: list[tuple[int, int, torch.Size]] = []
        self._policy_minibatch = MiniBatchStep(
            self._policy_step, policy_params, [self.optimizer], [self._lr, self._policy_sums], graph
        )
        self._encoder_minibatch = MiniBatchStep(
            self._encoder_step,
            [*self.encoder.parameters(), self.lagrange.log_lambda],
            [self.encoder_optimizer, self.lagrange.optimizer],
            [self._encoder_sums],
            # The other methods' encoder steps run eagerly, uncaptured (see Objective.graphable).
            graph and self.objective.graphable,
        )

    # ----------------------------------------------------------------------------------------------
    # Collection

    def process_env_step(self, obs, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        if "next_state" not in extras:
            raise KeyError("the env's extras lack 'next_state' (s_{t+1} before any reset), which the encoder needs")
        self.next_states[self.storage.step].copy_(extras["next_state"].to(self.device))
        self._reward_sums[1] += rewards.mean()
        super().process_env_step(obs, rewards, dones, extras)

    def compute_returns(self, obs) -> None:
        st = self.storage
        steps = st.step
        with self.stage_timer("encoder_reward"):
            states = st.observations["state"][:steps].flatten(0, 1)
            skills = st.observations["skill"][:steps].flatten(0, 1)
            next_states = self.next_states[:steps].flatten(0, 1)
            intrinsic = self.objective.intrinsic_reward(self.objective.embed(self.encoder, states, next_states), skills)
            st.rewards[:steps] += self.objective_config.intrinsic_weight * intrinsic.view(steps, -1, 1)
            self._reward_sums[0] = intrinsic.mean()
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
        intrinsic, extrinsic_sum, rewards_finite = torch.cat((self._reward_sums, finite)).tolist()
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
        loss_dict["intrinsic_reward"], loss_dict["extrinsic_reward"] = intrinsic, extrinsic
        return loss_dict

    def _update_stock(self, states: torch.Tensor, next_states: torch.Tensor, skills: torch.Tensor) -> dict[str, float]:
        with self.stage_timer("ppo_update"):
            loss_dict = self._guard_policy_update(super().update)
        self._check_policy_losses(loss_dict)
        with self.stage_timer("encoder_update"):
            loss_dict |= self._update_encoder(states, next_states, skills)
        return loss_dict

    def _update_fast(self, states: torch.Tensor, next_states: torch.Tensor, skills: torch.Tensor) -> dict[str, float]:
        policy, encoder = self._queue_updates_fast(states, next_states, skills)
        # rsl-rl's normaliser update makes ``torch.tensor(n, device=...)``, a blocking host→device copy
        # (pytorch/pytorch#120996). After both updates are queued, the host waits there for both; before
        # the encoder update, it would hold that update back until the PPO update had run.
        self._finish_policy_update()
        # The update's one host sync.
        values = torch.cat((policy, self._lr.view(1), encoder, self.lagrange.value.view(1))).tolist()
        loss_dict = dict(zip(("value", "surrogate", "entropy"), values[:3]))
        self.learning_rate = values[3]
        self._check_policy_losses(loss_dict)
        return loss_dict | self._encoder_logs(values[4:-1], values[-1])

    def _queue_updates_fast(self, states: torch.Tensor, next_states: torch.Tensor,
                            skills: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both updates queued without a host sync: the mean (value, surrogate, entropy) losses and the
        means of _ENCODER_LOGS, as device tensors."""
        side = self._encoder_stream
        if side is not None:
            current = torch.cuda.current_stream(self.device)
            rollout_ready = torch.cuda.Event()
            rollout_ready.record(current)
        with self.stage_timer("ppo_update"):
            policy = self._guard_policy_update(self._policy_update_fast)
        with self.stage_timer("encoder_update"):
            if side is None:
                encoder = self._encoder_update_fast(states, next_states, skills)
            else:
                # Queued after the PPO update on the host, so the random draws keep the stock path's order,
                # but waiting on the GPU only for the rollout, not for the PPO update.
                side.wait_event(rollout_ready)
                with torch.cuda.stream(side):
                    encoder = self._encoder_update_fast(states, next_states, skills)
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

    @staticmethod
    def _encoder_logs(means: list[float], lam: float) -> dict[str, float]:
        for name, value in zip(_ENCODER_LOGS, means, strict=True):
            if not math.isfinite(value):
                raise FloatingPointError(f"encoder {name} is {value}; refusing to continue (nothing was saved)")
        if not math.isfinite(lam):
            raise FloatingPointError(f"Lagrange multiplier is {lam}; refusing to continue (nothing was saved)")
        return dict(zip(_ENCODER_LOGS, means)) | {"lambda": lam}

    def _check_encoder_mini_batches(self, batch: int) -> None:
        m = self.objective_config.encoder_mini_batches
        if not 1 <= m <= batch:
            raise ValueError(f"ObjectiveConfig.encoder_mini_batches must be in [1, {batch}], got {m}")

    def _update_encoder(self, states: torch.Tensor, next_states: torch.Tensor, skills: torch.Tensor) -> dict[str, float]:
        """The stock encoder update: :meth:`_encoder_step` run eagerly over the epochs."""
        means = self._encoder_epochs(states, next_states, skills, lambda data, index: self._encoder_step(data[index]))
        return self._encoder_logs(means.tolist(), self.lagrange.value.item())

    def _encoder_epochs(self, states: torch.Tensor, next_states: torch.Tensor, skills: torch.Tensor,
                        step: Callable[[torch.Tensor, torch.Tensor], None]) -> torch.Tensor:
        """``encoder_epochs`` × ``encoder_mini_batches`` calls of ``step(data, index)`` on rows of (s, s′, z),
        a fresh permutation per epoch; the means of _ENCODER_LOGS as a device tensor."""
        cfg = self.objective_config
        batch, m = states.shape[0], cfg.encoder_mini_batches
        self._check_encoder_mini_batches(batch)
        data = torch.cat((states, next_states, skills), dim=1)
        self._encoder_sums.zero_()
        for _ in range(cfg.encoder_epochs):
            order = torch.randperm(batch, device=self.device)
            for i in range(m):
                step(data, order[i * batch // m : (i + 1) * batch // m])
        return self._encoder_sums / (cfg.encoder_epochs * m)

    # ----------------------------------------------------------------------------------------------
    # The fast path (see csd.fast_update)

    def _policy_data(self) -> torch.Tensor:
        """The rollout as one float (B, F) tensor: the actor's and the critic's normalised inputs, actions,
        old log-probabilities, values, returns, advantages and old distribution parameters.

        The inputs are normalised here, once for the whole rollout: the normalisers have no parameters
        and only change after the epochs, so this is what normalising each mini-batch computes.
        """
        st = self.storage
        obs = st.observations.flatten(0, 1)
        with torch.no_grad():
            columns = [
                self.actor.get_latent(obs),
                self.critic.get_latent(obs),
                st.actions.flatten(0, 1),
                st.actions_log_prob.flatten(0, 1),
                st.values.flatten(0, 1),
                st.returns.flatten(0, 1),
                st.advantages.flatten(0, 1),
                *(p.flatten(0, 1) for p in st.distribution_params),
            ]
        layout, start = [], 0
        for c in columns:
            width = c[0].numel()
            layout.append((start, start + width, c.shape[1:]))
            start += width
        self._policy_layout = layout
        return torch.cat([c.reshape(c.shape[0], -1).float() for c in columns], dim=1)

    def _policy_update_fast(self) -> torch.Tensor:
        """rsl-rl's PPO epochs (feed-forward, Adam, one GPU) without host syncs; the mean (value, surrogate,
        entropy) losses as a device tensor (3,). :meth:`_finish_policy_update` completes the update."""
        st = self.storage
        batch = st.num_envs * st.num_transitions_per_env
        m = self.num_mini_batches
        if not 1 <= m <= batch:
            raise ValueError("num_mini_batches must be between 1 and the rollout batch size.")
        # Drawn as rsl-rl's mini-batch generator draws it: one permutation for all epochs.
        indices = torch.randperm(batch, requires_grad=False, device=self.device)
        data = self._policy_data()
        self._lr.fill_(self.learning_rate)
        self._policy_sums.zero_()
        for _ in range(self.num_learning_epochs):
            for i in range(m):
                self._policy_minibatch(data, indices[i * batch // m : (i + 1) * batch // m])
        return self._policy_sums / (self.num_learning_epochs * m)

    def _finish_policy_update(self) -> None:
        """The end of rsl-rl's PPO update, after its epochs: the normalisers learn the rollout's
        observations, and the storage is cleared."""
        obs = self.storage.observations.flatten(0, 1)
        self.actor.update_normalization(obs)
        self.critic.update_normalization(obs)
        self.storage.clear()

    def _policy_step(self, batch: torch.Tensor) -> None:
        """One PPO mini-batch step on rows of :meth:`_policy_data` (rsl-rl's ``PPO.update`` loop body)."""
        actor_in, critic_in, actions, old_log_prob, old_values, returns, advantages, *old_params = (
            batch[:, start:stop].unflatten(1, shape) for start, stop, shape in self._policy_layout
        )
        actor, critic = self.actor, self.critic
        actor.distribution.update(mlp_forward(actor.mlp, actor_in))
        log_prob = actor.get_output_log_prob(actions)
        values = mlp_forward(critic.mlp, critic_in)
        params = actor.output_distribution_params
        entropy = actor.output_entropy
        if self.desired_kl is not None and self.schedule == "adaptive":
            with torch.no_grad():
                kl_mean = actor.get_kl_divergence(tuple(old_params), params).mean()
                self._lr.copy_(adaptive_learning_rate(self._lr, kl_mean, self.desired_kl))
        ratio = torch.exp(log_prob - old_log_prob.squeeze(-1))
        surrogate = -advantages.squeeze(-1) * ratio
        surrogate_clipped = -advantages.squeeze(-1) * torch.clamp(ratio, 1.0 - self.clip_param, 1.0 + self.clip_param)
        surrogate_loss = torch.max(surrogate, surrogate_clipped).mean()
        if self.use_clipped_value_loss:
            value_clipped = old_values + (values - old_values).clamp(-self.clip_param, self.clip_param)
            value_loss = torch.max((values - returns).pow(2), (value_clipped - returns).pow(2)).mean()
        else:
            value_loss = (returns - values).pow(2).mean()
        entropy_mean = entropy.mean()
        loss = surrogate_loss + self.value_loss_coef * value_loss - self.entropy_coef * entropy_mean
        self.optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(actor.parameters(), self.max_grad_norm)
        nn.utils.clip_grad_norm_(critic.parameters(), self.max_grad_norm)
        self.optimizer.step()
        self._policy_sums += torch.stack((value_loss, surrogate_loss, entropy_mean)).detach()

    def _encoder_update_fast(self, states: torch.Tensor, next_states: torch.Tensor, skills: torch.Tensor) -> torch.Tensor:
        """:meth:`_update_encoder` without host syncs (and graphed on CUDA); the means as a device tensor."""
        return self._encoder_epochs(states, next_states, skills, self._encoder_minibatch)

    def _encoder_step(self, batch: torch.Tensor) -> None:
        """One encoder step and one dual step on rows of (s, s′, z); gradients and the mean constraint
        are all-reduced when multi-GPU (the stock path only: the fast path is single-GPU)."""
        width = self._state_dim
        s, s_next, z = batch[:, :width], batch[:, width : 2 * width], batch[:, 2 * width :]
        y = self.objective.embed(self.encoder, s, s_next)
        columns = self.encoder.select
        terms = self.objective.encoder_loss(y, z, columns(s), columns(s_next), self.lagrange.value)
        if terms.total.requires_grad:  # DOMiNiC trains nothing by gradient
            self.encoder_optimizer.zero_grad()
            terms.total.backward()
            if self.is_multi_gpu:
                reduce_gradients_in_buckets(self.encoder.parameters(), self.gpu_world_size, self.grad_reduce_bucket_mb)
            self.encoder_optimizer.step()
        mean_constraint = self._all_reduce(terms.constraint.mean().detach())
        if self.is_multi_gpu:
            mean_constraint /= self.gpu_world_size
        if self.objective.constrained:
            self.lagrange.step(mean_constraint)
        self.objective.after_step(self.encoder, y.detach(), z, self._all_reduce)
        self._encoder_sums += torch.stack((
            terms.total.detach(),
            terms.objective.detach(),
            mean_constraint,
            (terms.constraint < 0).float().mean(),
            self.objective.skill_error(y.detach(), z).mean(),
        ))

    def _all_reduce(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` summed over the ranks, in place (unchanged on one process)."""
        if self.is_multi_gpu:
            torch.distributed.all_reduce(x, op=torch.distributed.ReduceOp.SUM)
        return x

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
        elif self._policy_minibatch.graphed and self._encoder_minibatch.graphed:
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
        saved["encoder_optimizer_state_dict"] = plain_optimizer_state(self.encoder_optimizer.state_dict())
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
                self.encoder_optimizer.load_state_dict(loaded_dict["encoder_optimizer_state_dict"])
                self.lagrange.optimizer.load_state_dict(loaded_dict["lagrange_optimizer_state_dict"])
        if self.fast_update:
            self.learning_rate = float(self.learning_rate)
            self._lr.fill_(self.learning_rate)
            make_fused(self.optimizer, self._capturable, lr=self._lr)
            make_fused(self.encoder_optimizer, self._capturable)
            make_fused(self.lagrange.optimizer, self._capturable)
            # Loading replaced the optimiser state tensors the captured graphs read.
            self._policy_minibatch.reset()
            self._encoder_minibatch.reset()
        return load_iteration

    def broadcast_parameters(self) -> None:
        super().broadcast_parameters()
        for tensor in [*self.encoder.state_dict().values(), self.lagrange.log_lambda.data]:
            torch.distributed.broadcast(tensor, src=0)


def rsl_rl_cfg(cfg: TrainConfig, episode_length: int, encoder_columns: tuple[int, int] | None = None) -> dict:
    """The rsl-rl runner configuration of a training config (a fresh dict; rsl-rl mutates parts of it);
    ``encoder_columns``: the state columns the encoder reads (:func:`csd.encoder.encoder_columns`), ``None``: all.

    Keys: ``num_steps_per_env``, ``save_interval``, ``obs_groups`` (actor ← policy, critic ← critic),
    ``check_for_nan``, ``algorithm`` (``class_name`` = this module's :class:`SkillPPO`, the PPO table of
    :class:`csd.config.PPOConfig`, its learning-path switches and ``skill_cfg``), ``actor`` and ``critic`` (rsl-rl ``MLPModel``,
    ELU, the Gaussian action distribution on the actor, sampled without a host sync: :class:`SyncFreeGaussian`).
    """
    p = cfg.ppo
    return {
        "num_steps_per_env": p.num_steps_per_env,
        "save_interval": cfg.save_interval,
        "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
        "check_for_nan": True,
        "algorithm": {
            "class_name": "csd.ppo:SkillPPO",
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
                "class_name": "csd.ppo:SyncFreeGaussian",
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
