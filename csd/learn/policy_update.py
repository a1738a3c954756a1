"""rsl-rl's PPO update (feed-forward actor and critic, Adam, one GPU) without host syncs in its epoch loop: the
fast path of :class:`csd.learn.skill_ppo.SkillPPO`'s PPO update, built from the pieces of :mod:`csd.learn.sync_free`."""

from __future__ import annotations

import torch
from rsl_rl.algorithms import PPO
from torch import nn

from csd.learn.mlp import mlp_forward
from csd.learn.sync_free import MiniBatchStep, adaptive_learning_rate


class FastPolicyUpdate:
    """The PPO update of ``ppo``, whose optimiser is a fused Adam that reads :attr:`lr` (``graph``: capturable,
    and each mini-batch step replayed as a CUDA graph).

    Attributes:
        lr: the adaptive learning rate, float32 scalar on the device (the fused CUDA kernel reads it there).
        minibatch: the mini-batch step.
    """

    def __init__(self, ppo: PPO, lr: torch.Tensor, graph: bool) -> None:
        self.ppo = ppo
        self.lr = lr
        # Device sums over the update's mini-batches: (value, surrogate, entropy, learning rate of the step).
        self.sums = torch.zeros(4, device=ppo.device)
        # Column layout of the update's (B, F) data: (start, stop, per-sample shape) per field.
        self.layout: list[tuple[int, int, torch.Size]] = []
        self.minibatch = MiniBatchStep(self.step, ppo.optimizer.param_groups[0]["params"], [ppo.optimizer],
                                       [lr, self.sums], graph)

    def data(self) -> torch.Tensor:
        """The rollout as one float (B, F) tensor: the actor's and the critic's normalised inputs, actions,
        old log-probabilities, values, returns, advantages and old distribution parameters.

        The inputs are normalised here, once for the whole rollout: the normalisers have no parameters
        and only change after the epochs, so this is what normalising each mini-batch computes.
        """
        ppo = self.ppo
        st = ppo.storage
        obs = st.observations.flatten(0, 1)
        with torch.no_grad():
            columns = [
                ppo.actor.get_latent(obs),
                ppo.critic.get_latent(obs),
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
        self.layout = layout
        return torch.cat([c.reshape(c.shape[0], -1).float() for c in columns], dim=1)

    def queue(self) -> torch.Tensor:
        """rsl-rl's PPO epochs (feed-forward, Adam, one GPU) without host syncs; the mean (value, surrogate,
        entropy) losses and the mean learning rate of the steps as a device tensor (4,). :meth:`finish` completes the update."""
        ppo = self.ppo
        st = ppo.storage
        batch = st.num_envs * st.num_transitions_per_env
        m = ppo.num_mini_batches
        if not 1 <= m <= batch:
            raise ValueError("num_mini_batches must be between 1 and the rollout batch size.")
        # Drawn as rsl-rl's mini-batch generator draws it: one permutation for all epochs.
        indices = torch.randperm(batch, requires_grad=False, device=ppo.device)
        data = self.data()
        self.lr.fill_(ppo.learning_rate)
        self.sums.zero_()
        for _ in range(ppo.num_learning_epochs):
            for i in range(m):
                self.minibatch(data, indices[i * batch // m : (i + 1) * batch // m])
        return self.sums / (ppo.num_learning_epochs * m)

    def finish(self) -> None:
        """The end of rsl-rl's PPO update, after its epochs: the normalisers learn the rollout's
        observations, and the storage is cleared."""
        ppo = self.ppo
        obs = ppo.storage.observations.flatten(0, 1)
        ppo.actor.update_normalization(obs)
        ppo.critic.update_normalization(obs)
        ppo.storage.clear()

    def step(self, batch: torch.Tensor) -> None:
        """One PPO mini-batch step on rows of :meth:`data` (rsl-rl's ``PPO.update`` loop body)."""
        ppo = self.ppo
        actor_in, critic_in, actions, old_log_prob, old_values, returns, advantages, *old_params = (
            batch[:, start:stop].unflatten(1, shape) for start, stop, shape in self.layout
        )
        actor, critic = ppo.actor, ppo.critic
        actor.distribution.update(mlp_forward(actor.mlp, actor_in))
        log_prob = actor.get_output_log_prob(actions)
        values = mlp_forward(critic.mlp, critic_in)
        params = actor.output_distribution_params
        entropy = actor.output_entropy
        if ppo.desired_kl is not None and ppo.schedule == "adaptive":
            with torch.no_grad():
                kl_mean = actor.get_kl_divergence(tuple(old_params), params).mean()
                self.lr.copy_(adaptive_learning_rate(self.lr, kl_mean, ppo.desired_kl))
        ratio = torch.exp(log_prob - old_log_prob.squeeze(-1))
        surrogate = -advantages.squeeze(-1) * ratio
        surrogate_clipped = -advantages.squeeze(-1) * torch.clamp(ratio, 1.0 - ppo.clip_param, 1.0 + ppo.clip_param)
        surrogate_loss = torch.max(surrogate, surrogate_clipped).mean()
        if ppo.use_clipped_value_loss:
            value_clipped = old_values + (values - old_values).clamp(-ppo.clip_param, ppo.clip_param)
            value_loss = torch.max((values - returns).pow(2), (value_clipped - returns).pow(2)).mean()
        else:
            value_loss = (returns - values).pow(2).mean()
        entropy_mean = entropy.mean()
        loss = surrogate_loss + ppo.value_loss_coef * value_loss - ppo.entropy_coef * entropy_mean
        ppo.optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(actor.parameters(), ppo.max_grad_norm)
        nn.utils.clip_grad_norm_(critic.parameters(), ppo.max_grad_norm)
        ppo.optimizer.step()
        self.sums += torch.stack((value_loss, surrogate_loss, entropy_mean, self.lr)).detach()
