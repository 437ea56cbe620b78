"""The SAC update of the NBV agent: Stable-Baselines3's, less the work it throws away.

In SB3's `SAC.train` the actor's loss reads the critics' Q-values with gradient through the
critics' own feature extractor. The actor's optimizer steps only the actor, and the critics'
gradients are zeroed before their next step, so that backward pass through the critics'
conv encoders (a third of the update's backward work with the NBV extractor) is discarded.
`NBVSAC` reads the critics' features for the actor's loss without gradient; the gradient
reaching the actor (through the actions) is the same, so every parameter after an update is
the same as SB3's (checked by `mem bench sac`, which times both on one replay buffer).

The update's phases are methods (`_entropy_step`, `_td_target`, `_critic_step`,
`_actor_step`) so that the benchmark can time each one.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3 import SAC
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.utils import polyak_update

LOSSES = ("ent_coef", "ent_coef_loss", "actor_loss", "critic_loss")
"""The training scalars logged after each `train` call, as SB3 names them (`train/...`)."""


class NBVSAC(SAC):
    """SAC whose update skips the critics' extractor backward of the actor's loss; otherwise
    SB3's `SAC.train`, step for step (entropy tuning, clipped double-Q target, Polyak
    averaging of the target critics, the same logged scalars)."""

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        logs: dict[str, list[float]] = {k: [] for k in LOSSES}
        for step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            if self.use_sde:
                self.actor.reset_noise()
            actions_pi, log_prob = self.actor.action_log_prob(data.observations)
            log_prob = log_prob.reshape(-1, 1)
            ent_coef = self._entropy_step(log_prob, logs)
            self._critic_step(data, self._td_target(data, ent_coef), logs)
            self._actor_step(data, actions_pi, log_prob, ent_coef, logs)
            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, values in logs.items():
            if values:
                self.logger.record(f"train/{key}", float(np.mean(values)))

    def _entropy_step(self, log_prob: torch.Tensor, logs: dict) -> torch.Tensor:
        """The entropy coefficient of this step; when tuned, one step of its optimizer toward
        the target entropy (on the coefficient before the step, as SB3 does)."""
        if self.ent_coef_optimizer is None or self.log_ent_coef is None:
            ent_coef = self.ent_coef_tensor
        else:
            ent_coef = torch.exp(self.log_ent_coef.detach())
            loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
            logs["ent_coef_loss"].append(loss.item())
            self.ent_coef_optimizer.zero_grad()
            loss.backward()
            self.ent_coef_optimizer.step()
        logs["ent_coef"].append(ent_coef.item())
        return ent_coef

    @torch.no_grad()
    def _td_target(self, data: ReplayBufferSamples, ent_coef: torch.Tensor) -> torch.Tensor:
        """r + gamma (1 - done) (min_i Q'_i(s', a') - alpha log pi(a'|s')), a' ~ pi(s')."""
        next_actions, next_log_prob = self.actor.action_log_prob(data.next_observations)
        next_q = torch.cat(self.critic_target(data.next_observations, next_actions), dim=1)
        next_q = next_q.min(dim=1, keepdim=True).values - ent_coef * next_log_prob.reshape(-1, 1)
        discounts = data.discounts if data.discounts is not None else self.gamma
        return data.rewards + (1 - data.dones) * discounts * next_q

    def _critic_step(self, data: ReplayBufferSamples, target: torch.Tensor, logs: dict) -> None:
        """One optimizer step of both critics (and their extractor) on the TD error."""
        current = self.critic(data.observations, data.actions)
        loss = 0.5 * sum(F.mse_loss(q, target) for q in current)
        logs["critic_loss"].append(loss.item())
        self.critic.optimizer.zero_grad()
        loss.backward()
        self.critic.optimizer.step()

    def _actor_step(
        self,
        data: ReplayBufferSamples,
        actions_pi: torch.Tensor,
        log_prob: torch.Tensor,
        ent_coef: torch.Tensor,
        logs: dict,
    ) -> None:
        """One optimizer step of the actor on alpha log pi - min_i Q_i(s, pi(s)), the critics'
        features (after their step) read without gradient."""
        with torch.no_grad():
            features = self.critic.extract_features(
                data.observations, self.critic.features_extractor
            )
        q_input = torch.cat([features, actions_pi], dim=1)
        q_pi = torch.cat([q(q_input) for q in self.critic.q_networks], dim=1)
        loss = (ent_coef * log_prob - q_pi.min(dim=1, keepdim=True).values).mean()
        logs["actor_loss"].append(loss.item())
        self.actor.optimizer.zero_grad()
        loss.backward()
        self.actor.optimizer.step()
