"""The shared A2C machinery (algo_spec section 1): rollout batch, rewards, returns, losses, update.

One update = one on-policy batch of ``T_B`` control steps from ``B`` env copies, one RMSprop
step over every agent's parameters, joint gradient-norm clipping. Nothing here depends on the
communication protocol.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from pydantic import ConfigDict, Field

from netmarl.algos.policy import Evaluated, NetworkedPolicy, State
from netmarl.config import StrictModel
from netmarl.nn import allow_recompiles, deferred_weight_grads

__all__ = ["A2CConfig", "Batch", "RolloutBuffer", "spatial_weights", "training_rewards",
           "nstep_returns", "A2CLearner", "NumericalError"]


class NumericalError(RuntimeError):
    """A NaN or infinity appeared in a loss term, a gradient or a parameter."""


class A2CConfig(StrictModel):
    """Hyper-parameters of the A2C learner (defaults: the reference CACC NeurComm config).

    Every number must be finite (``--set a2c.lr=.inf`` is a config error, issue 7); in
    particular ``reward_norm > 0``, so reward normalisation never divides by zero.
    """

    model_config = ConfigDict(allow_inf_nan=False)  # merged with StrictModel's settings

    batch_size: int = Field(60, ge=1, description="T_B: control steps per update")
    gamma: float = Field(0.99, ge=0, le=1)
    lr: float = Field(5e-4, gt=0, description="RMSprop learning rate")
    lr_decay: Literal["constant", "linear"] = "constant"
    lr_min: float = Field(0.0, ge=0)
    rms_alpha: float = Field(0.99, gt=0, lt=1)
    rms_eps: float = Field(1e-5, gt=0)
    max_grad_norm: float = Field(40.0, gt=0, description="joint L2 clip over all agents")
    value_coef: float = Field(0.5, ge=0)
    entropy_coef: float = Field(0.05, ge=0)
    reward_norm: float = Field(5000.0, gt=0, description="rewards are divided by this")
    reward_clip: float = Field(-1.0, description="clip |r| after normalising; <= 0 is off")
    coop_gamma: float = Field(-1.0, le=1, description="spatial discount; < 0 = global reward")
    hidden: int = Field(64, ge=1, description="width of every layer and of the LSTM")


@dataclass
class Batch:
    """One rollout batch, time-major. Rewards are the environment's raw local rewards."""

    obs: torch.Tensor  # [T, B, N, S]
    fingerprints: torch.Tensor  # [T, B, N, A]  policies of step t-1
    first: torch.Tensor  # [T, B] bool  step t starts an episode
    actions: torch.Tensor  # [T, B, N] int64
    rewards: torch.Tensor  # [T, B, N]
    values: torch.Tensor  # [T, B, N]  rollout values (same hidden state as the policy)
    done: torch.Tensor  # [T, B] bool  step t ended an episode
    next_obs: torch.Tensor  # [T, B, N, S]  state reached by step t (terminal one if done)
    bootstrap: torch.Tensor  # [B, N]  V after the batch (ignored where done[-1])
    start_state: State  # (h, c) before step 0, each [N, B, H]


class RolloutBuffer:
    """Preallocated storage for ``T`` steps of ``B`` copies (no allocation per step)."""

    def __init__(self, T: int, B: int, N: int, S: int, A: int):
        self.T = T
        self.obs = torch.zeros(T, B, N, S)
        self.fingerprints = torch.zeros(T, B, N, A)
        self.first = torch.zeros(T, B, dtype=torch.bool)
        self.actions = torch.zeros(T, B, N, dtype=torch.int64)
        self.rewards = torch.zeros(T, B, N)
        self.values = torch.zeros(T, B, N)
        self.done = torch.zeros(T, B, dtype=torch.bool)
        self.next_obs = torch.zeros(T, B, N, S)

    def batch(self, bootstrap: torch.Tensor, start_state: State) -> Batch:
        return Batch(self.obs, self.fingerprints, self.first, self.actions, self.rewards,
                     self.values, self.done, self.next_obs, bootstrap, start_state)


def spatial_weights(distances: np.ndarray, coop_gamma: float) -> torch.Tensor:
    """Reward-sharing matrix ``W [N, N]``: agent ``i`` learns from ``sum_j W[i, j] r_j``.

    ``coop_gamma < 0``: every agent gets the global reward (``W = 1``). Otherwise
    ``W[i, j] = coop_gamma ** d(i, j)``, with unreachable agents (``d = -1``) left out
    (algo_spec 1.3). ``coop_gamma = 0`` is the purely local reward (``0 ** 0 = 1``); the
    reference crashes there.
    """
    d = torch.as_tensor(np.array(distances), dtype=torch.float64)
    if coop_gamma < 0:
        return torch.ones_like(d, dtype=torch.float32)
    w = torch.where(d >= 0, torch.tensor(coop_gamma, dtype=torch.float64) ** d.clamp(min=0), 0.0)
    return w.to(torch.float32)


def training_rewards(rewards: torch.Tensor, weights: torch.Tensor, reward_norm: float,
                     reward_clip: float = -1.0) -> torch.Tensor:
    """``r~ [T, B, N]`` = shared, normalised (and optionally clipped) rewards."""
    shared = torch.einsum("tbj,ij->tbi", rewards, weights) / reward_norm
    return shared.clamp(-reward_clip, reward_clip) if reward_clip > 0 else shared


def nstep_returns(rewards: torch.Tensor, done: torch.Tensor, bootstrap: torch.Tensor,
                  gamma: float) -> torch.Tensor:
    """All-n-step bootstrapped returns (algo_spec 1.4), ``[T, B, N]``.

    ``R_t = r~_t + gamma (1 - done_t) R_{t+1}``, with ``R_T = bootstrap``.
    """
    returns = torch.empty_like(rewards)
    running = bootstrap
    keep = (~done).to(rewards.dtype)[..., None]  # [T, B, 1]
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = rewards[t] + gamma * keep[t] * running
        returns[t] = running
    return returns


class A2CLearner:
    """Owns the optimiser; turns a :class:`Batch` into one update of every agent."""

    def __init__(self, policy: NetworkedPolicy, config: A2CConfig, distances: np.ndarray,
                 total_steps: int):
        self.policy, self.config, self.total_steps = policy, config, total_steps
        self.optimizer = torch.optim.RMSprop(policy.parameters(), lr=config.lr,
                                             alpha=config.rms_alpha, eps=config.rms_eps,
                                             foreach=True)
        self.weights = spatial_weights(distances, config.coop_gamma)  # [N, N]
        self._recompute_terms = None
        self._optimizer_step = self.optimizer.step
        self._tensor_lr = False  # set by enable_compile

    def set_progress(self, env_steps: int) -> float:
        """Apply the learning-rate schedule for ``env_steps`` done; returns the rate."""
        cfg = self.config
        lr = cfg.lr
        if cfg.lr_decay == "linear":
            lr = max(cfg.lr_min, cfg.lr * (1.0 - env_steps / self.total_steps))
        for group in self.optimizer.param_groups:
            if isinstance(group["lr"], torch.Tensor):  # the compiled step's: set in place
                group["lr"].fill_(lr)
            elif self._tensor_lr:  # a float restored from an eager run's checkpoint
                group["lr"] = torch.tensor(lr)
            else:
                group["lr"] = lr
        return lr

    def update(self, batch: Batch, step: int, tracked: Evaluated | None = None
               ) -> dict[str, float]:
        """One gradient step on ``batch``; ``step`` (env steps) names the update in errors.

        ``tracked`` holds the rollout's own graph (:meth:`NetworkedPolicy.act_tracked`); without
        it the batch is recomputed from its start state, as the reference does.
        """
        cfg = self.config
        with torch.no_grad():
            rewards = training_rewards(batch.rewards, self.weights, cfg.reward_norm,
                                       cfg.reward_clip)
            returns = nstep_returns(rewards, batch.done, batch.bootstrap, cfg.gamma)
            advantages = returns - batch.values
        terms, logs = self.losses(batch, returns, advantages, tracked)
        for name, value in terms.items():
            if not torch.isfinite(value):
                raise NumericalError(f"{name} is {value.item()} at env step {step}")
        loss = sum(terms.values())
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.policy.parameters(), cfg.max_grad_norm)
        if not math.isfinite(float(grad_norm)):
            raise NumericalError(f"gradient norm is {float(grad_norm)} at env step {step}"
                                 f"{self._first_bad_gradient()}")
        self._optimizer_step()
        self.policy.protocol.after_update(self.policy)
        self.check_parameters(step)
        logs.update({k: float(v.detach()) for k, v in terms.items()}, grad_norm=float(grad_norm),
                    loss=float(loss.detach()))
        return logs

    def _first_bad_gradient(self) -> str:
        """`` (first in <name>)`` for the first parameter with a non-finite gradient, or ``""``."""
        for name, p in self.policy.named_parameters():
            if p.grad is not None and not bool(torch.isfinite(p.grad).all()):
                return f" (first in {name})"
        return ""

    def check_parameters(self, step: int) -> None:
        """Raise :class:`NumericalError` if the optimiser step left a non-finite parameter.

        Finite loss terms and a finite gradient norm can still give an infinite parameter (a huge
        learning rate overflows float32). The trainer checkpoints only after a successful
        iteration, so raising here keeps the last checkpoint the last good one (issue 7).

        Args:
            step: env steps done, named in the message.
        """
        with torch.no_grad():
            sums = torch.stack([p.sum() for p in self.policy.parameters()])
            if bool(torch.isfinite(sums).all()):  # fast path: a NaN or inf makes its sum one
                return
            for name, p in self.policy.named_parameters():
                bad = ~torch.isfinite(p)
                if not bad.any():
                    continue
                first = p[bad].flatten()[0].item()
                raise NumericalError(
                    f"parameter {name} has {int(bad.sum())} non-finite values (e.g. {first}) "
                    f"after the update at env step {step}; the last checkpoint is kept")

    def enable_compile(self) -> None:
        """Compile the recomputed forward pass and its backward, and the RMSprop step, with
        ``torch.compile``.

        The compiled RMSprop step updates every parameter in a few fused loops instead of one
        ``foreach`` kernel per operation (about 2x faster per update for ImagComm on CACC). Its
        learning rate becomes a 0-d tensor, changed in place by :meth:`set_progress`, so that a
        decaying rate does not recompile the step.
        """
        allow_recompiles()
        self._recompute_terms = torch.compile(self._loss_tensors, dynamic=False)
        self._tensor_lr = True
        for group in self.optimizer.param_groups:
            group["lr"] = torch.tensor(float(group["lr"]))
        self._optimizer_step = torch.compile(self.optimizer.step)

    def recompute(self, batch: Batch) -> Evaluated:
        """Re-run the batch from its start state (all agents, all steps) with autograd."""
        T, B, N = batch.actions.shape
        out = self.policy.unroll(batch.obs, batch.fingerprints, batch.first, batch.start_state)
        chosen, entropy, values = self.policy.evaluate_actions(
            out.hidden, batch.actions.reshape(T * B, N))
        return Evaluated(chosen, entropy, values, out.aux)

    def losses(self, batch: Batch, returns: torch.Tensor, advantages: torch.Tensor,
               tracked: Evaluated | None = None
               ) -> tuple[dict[str, torch.Tensor], dict[str, float]]:
        """Policy, value, entropy and protocol losses: per-agent means, summed over agents.

        Returns the loss terms (with autograd history) and scalar logs.
        """
        if tracked is None and self._recompute_terms is not None:
            terms, logs = self._recompute_terms(batch, returns, advantages, None)
        else:  # eager: the recomputed batch's per-step weight gradients in one product each
            with deferred_weight_grads(tracked is None):
                terms, logs = self._loss_tensors(batch, returns, advantages, tracked)
        return terms, {k: float(v) for k, v in logs.items()}

    def _loss_tensors(self, batch: Batch, returns: torch.Tensor, advantages: torch.Tensor,
                      tracked: Evaluated | None
                      ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """:meth:`losses` on tensors only (what :meth:`enable_compile` compiles)."""
        cfg = self.config
        T, B, N = batch.actions.shape
        ev = tracked if tracked is not None else self.recompute(batch)
        ret = returns.reshape(T * B, N).T  # [N, R]
        adv = advantages.reshape(T * B, N).T
        terms = {
            "policy_loss": -(ev.log_prob * adv).mean(dim=1).sum(),
            "value_loss": cfg.value_coef * ((ret - ev.value) ** 2).mean(dim=1).sum(),
            "entropy_loss": -cfg.entropy_coef * ev.entropy.mean(dim=1).sum(),
        }
        aux_loss, logs = self.policy.protocol.auxiliary_loss(ev.aux, batch)
        if aux_loss.requires_grad:
            terms["imag_loss"] = aux_loss
        logs["entropy"] = ev.entropy.detach().mean()
        return terms, logs
