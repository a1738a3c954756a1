"""rsl-rl PPO with a skill-discovery reward, plugged in the way rsl-rl plugs in RND.

:class:`SkillPPO` subclasses :class:`rsl_rl.algorithms.PPO` and adds, like
``rsl_rl.extensions.RandomNetworkDistillation``, its own module (the encoder φ and the Lagrange
multiplier λ), optimisers and state dict:

* ``process_env_step``: r_int from (s_t, s_{t+1}, z) with φ as it is during collection, where s_t and
  z are the ``state`` and ``skill`` groups of the observation the action was taken from and s_{t+1} is
  ``extras["next_state"]`` (the successor before any reset). The PPO reward is
  ``intrinsic_weight · r_int + extrinsic`` (the env's reward, already weighted). s_{t+1} is kept in the
  module's own buffer; s_t and z are already in rsl-rl's rollout storage.
* ``update``: the PPO update, then ``encoder_epochs × encoder_mini_batches`` encoder steps on the same
  rollout, each followed by a dual step on λ (see :mod:`csd.objectives`).
* ``save`` / ``load``: the encoder, its optimiser, λ and λ's optimiser travel with the checkpoint.

A non-finite loss raises :class:`FloatingPointError` out of ``update``, before the runner could
checkpoint the poisoned weights.
"""

from __future__ import annotations

import math

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.models import MLPModel
from rsl_rl.storage import RolloutStorage
from rsl_rl.utils import reduce_gradients_in_buckets

from csd.config import ObjectiveConfig, SkillConfig, TrainConfig, from_dict, to_dict
from csd.encoder import SkillEncoder
from csd.objectives import LagrangeMultiplier, make_objective

_GROUPS = ("policy", "critic", "state", "skill")


class SkillPPO(PPO):
    """PPO whose reward adds the intrinsic reward of a skill-discovery objective.

    Args:
        actor, critic, storage: as for :class:`rsl_rl.algorithms.PPO` (built by ``construct_algorithm``).
        skill_cfg: ``{"skill": SkillConfig dict, "objective": ObjectiveConfig dict, "episode_length": N}``
            (see :func:`rsl_rl_cfg`).
        device, multi_gpu_cfg, **ppo_kwargs: passed on to PPO.
    """

    def __init__(
        self,
        actor: MLPModel,
        critic: MLPModel,
        storage: RolloutStorage,
        skill_cfg: dict,
        device: str = "cpu",
        multi_gpu_cfg: dict | None = None,
        **ppo_kwargs,
    ) -> None:
        super().__init__(actor, critic, storage, device=device, multi_gpu_cfg=multi_gpu_cfg, **ppo_kwargs)
        unknown = set(skill_cfg) - {"skill", "objective", "episode_length"}
        if unknown:
            raise ValueError(f"SkillPPO.skill_cfg: unknown key(s) {sorted(unknown)}")
        self.skill_config: SkillConfig = from_dict(SkillConfig, skill_cfg["skill"], "skill_cfg.skill")
        self.objective_config: ObjectiveConfig = from_dict(ObjectiveConfig, skill_cfg["objective"], "skill_cfg.objective")
        obs = storage.observations
        missing = [g for g in _GROUPS if g not in obs.keys()]
        if missing:
            raise ValueError(f"the env's observations lack the group(s) {missing}; the skill contract needs {list(_GROUPS)}")
        state_dim, skill_dim = obs["state"].shape[-1], obs["skill"].shape[-1]
        if skill_dim != self.skill_config.skill_dim:
            raise ValueError(
                f"the env's 'skill' group has width {skill_dim}, but SkillConfig.skill_dim is {self.skill_config.skill_dim}"
            )
        self.encoder = SkillEncoder(state_dim, skill_dim, self.skill_config.encoder_hidden).to(device)
        self.encoder_optimizer = torch.optim.Adam(self.encoder.parameters(), lr=self.objective_config.encoder_lr)
        self.lagrange = LagrangeMultiplier(self.objective_config.lambda_init, self.objective_config.lambda_lr, device)
        self.objective = make_objective(self.objective_config, int(skill_cfg["episode_length"]))
        # s_{t+1} per rollout step, float (T, N, S); allocated outside inference mode so it can feed autograd.
        self.next_states = torch.zeros(storage.num_transitions_per_env, storage.num_envs, state_dim, device=device)
        self.intrinsic_rewards: torch.Tensor | None = None
        # Sums over the rollout of the per-step means of (intrinsic, extrinsic) reward, on the device.
        self._reward_sums = torch.zeros(2, device=device)

    # ----------------------------------------------------------------------------------------------
    # Collection

    def process_env_step(self, obs, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> None:
        if "next_state" not in extras:
            raise KeyError("the env's extras lack 'next_state' (s_{t+1} before any reset), which the encoder needs")
        state = self.transition.observations["state"]
        skill = self.transition.observations["skill"]
        next_state = extras["next_state"].to(self.device)
        intrinsic = self.objective.intrinsic_reward(self.encoder.transition(state, next_state), skill)
        self.next_states[self.storage.step].copy_(next_state)
        self.intrinsic_rewards = intrinsic
        self._reward_sums += torch.stack((intrinsic.mean(), rewards.mean()))
        super().process_env_step(obs, self.objective_config.intrinsic_weight * intrinsic + rewards, dones, extras)

    # ----------------------------------------------------------------------------------------------
    # Learning

    def update(self) -> dict[str, float]:
        steps = self.storage.step
        # Views of this rollout; PPO.update only rewinds the storage cursor, it does not overwrite them.
        states = self.storage.observations["state"].flatten(0, 1)
        skills = self.storage.observations["skill"].flatten(0, 1)
        next_states = self.next_states.flatten(0, 1)
        reward_means = (self._reward_sums / max(steps, 1)).tolist()
        self._reward_sums.zero_()

        if not bool(torch.isfinite(self.storage.rewards[:steps]).all()):
            raise FloatingPointError(
                "the rollout's rewards are not finite (the env's reward, extras['next_state'] or φ); "
                "refusing to update (nothing was saved)"
            )
        try:
            loss_dict = super().update()
        except RuntimeError as e:
            if not all(bool(torch.isfinite(p).all()) for p in self.optimizer.param_groups[0]["params"]):
                raise FloatingPointError("the PPO update made the actor/critic weights not finite") from e
            raise
        for name, value in loss_dict.items():
            if not math.isfinite(value):
                raise FloatingPointError(f"PPO {name} loss is {value}; refusing to continue (nothing was saved)")
        loss_dict |= self._update_encoder(states, next_states, skills)
        loss_dict["intrinsic_reward"], loss_dict["extrinsic_reward"] = reward_means
        return loss_dict

    def _update_encoder(self, states: torch.Tensor, next_states: torch.Tensor, skills: torch.Tensor) -> dict[str, float]:
        cfg = self.objective_config
        batch = states.shape[0]
        if not 1 <= cfg.encoder_mini_batches <= batch:
            raise ValueError(f"ObjectiveConfig.encoder_mini_batches must be in [1, {batch}], got {cfg.encoder_mini_batches}")
        # Sums on the device, read once at the end: (total, objective, constraint, violated fraction, skill error).
        sums = torch.zeros(5, device=self.device)
        for _ in range(cfg.encoder_epochs):
            order = torch.randperm(batch, device=self.device)
            for i in range(cfg.encoder_mini_batches):
                idx = order[i * batch // cfg.encoder_mini_batches : (i + 1) * batch // cfg.encoder_mini_batches]
                s, s_next, z = states[idx], next_states[idx], skills[idx]
                dphi = self.encoder.transition(s, s_next)
                terms = self.objective.encoder_loss(dphi, z, s, s_next, self.lagrange.value)
                self.encoder_optimizer.zero_grad()
                terms.total.backward()
                if self.is_multi_gpu:
                    reduce_gradients_in_buckets(self.encoder.parameters(), self.gpu_world_size, self.grad_reduce_bucket_mb)
                self.encoder_optimizer.step()
                mean_constraint = terms.constraint.mean().detach()
                if self.is_multi_gpu:
                    torch.distributed.all_reduce(mean_constraint, op=torch.distributed.ReduceOp.SUM)
                    mean_constraint /= self.gpu_world_size
                self.lagrange.step(mean_constraint)
                sums += torch.stack((
                    terms.total.detach(),
                    terms.objective.detach(),
                    mean_constraint,
                    (terms.constraint < 0).float().mean(),
                    self.objective.skill_error(dphi.detach(), z).mean(),
                ))
        means = (sums / (cfg.encoder_epochs * cfg.encoder_mini_batches)).tolist()
        lam = self.lagrange.value.item()
        names = ("encoder", "encoder_objective", "constraint", "constraint_violation", "skill_error")
        for name, value in zip(names, means):
            if not math.isfinite(value):
                raise FloatingPointError(f"encoder {name} is {value}; refusing to continue (nothing was saved)")
        if not math.isfinite(lam):
            raise FloatingPointError(f"Lagrange multiplier is {lam}; refusing to continue (nothing was saved)")
        return dict(zip(names, means)) | {"lambda": lam}

    # ----------------------------------------------------------------------------------------------
    # Modes, checkpoints, distribution

    def train_mode(self) -> None:
        super().train_mode()
        self.encoder.train()

    def eval_mode(self) -> None:
        super().eval_mode()
        self.encoder.eval()

    def save(self) -> dict:
        saved = super().save()
        saved["encoder_state_dict"] = self.encoder.state_dict()
        saved["encoder_optimizer_state_dict"] = self.encoder_optimizer.state_dict()
        saved["lagrange_state_dict"] = self.lagrange.state_dict()
        saved["lagrange_optimizer_state_dict"] = self.lagrange.optimizer.state_dict()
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
        return load_iteration

    def broadcast_parameters(self) -> None:
        super().broadcast_parameters()
        for tensor in [*self.encoder.state_dict().values(), self.lagrange.log_lambda.data]:
            torch.distributed.broadcast(tensor, src=0)


def rsl_rl_cfg(cfg: TrainConfig, episode_length: int) -> dict:
    """The rsl-rl runner configuration of a training config (a fresh dict; rsl-rl mutates parts of it).

    Keys: ``num_steps_per_env``, ``save_interval``, ``obs_groups`` (actor ← policy, critic ← critic),
    ``check_for_nan``, ``algorithm`` (``class_name`` = this module's :class:`SkillPPO`, the PPO table of
    :class:`csd.config.PPOConfig`, and ``skill_cfg``), ``actor`` and ``critic`` (rsl-rl ``MLPModel``,
    ELU, the Gaussian action distribution on the actor).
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
            "skill_cfg": {"skill": to_dict(cfg.skill), "objective": to_dict(cfg.objective), "episode_length": episode_length},
        },
        "actor": {
            "class_name": "rsl_rl.models:MLPModel",
            "hidden_dims": list(p.actor_hidden),
            "activation": "elu",
            "obs_normalization": p.obs_normalization,
            "distribution_cfg": {
                "class_name": "rsl_rl.modules:GaussianDistribution",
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
