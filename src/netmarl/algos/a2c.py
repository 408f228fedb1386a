"""The shared actor-critic machinery: rollout batch, rewards, returns, losses, update.

By default one update is A2C as the reference code does it (docs/algorithms.md): one on-policy
batch of ``T_B`` control steps from ``B`` env copies, n-step returns, one RMSprop step over every
agent's parameters, joint gradient-norm clipping. The same learner has PPO-style options
(:class:`A2CConfig`): GAE(lambda) advantages, ``epochs`` passes over each batch in
``minibatches`` groups of env copies, the clipped surrogate objective, value clipping, advantage
normalisation and an entropy schedule. With their defaults the update is exactly A2C's. Nothing
here depends on the communication protocol.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from pydantic import ConfigDict, Field

from netmarl.algos.optim import make_optimizer
from netmarl.algos.policy import Evaluated, NetworkedPolicy, State
from netmarl.config import StrictModel
from netmarl.nn import allow_recompiles, deferred_weight_grads

__all__ = ["A2CConfig", "Batch", "RolloutBuffer", "spatial_weights", "training_rewards",
           "nstep_returns", "gae_advantages", "normalize_advantages", "A2CLearner",
           "NumericalError"]


class NumericalError(RuntimeError):
    """A NaN or infinity appeared in a loss term, a gradient or a parameter."""


class A2CConfig(StrictModel):
    """Hyper-parameters of the learner (defaults: the reference CACC NeurComm config, A2C).

    Every number must be finite (``--set a2c.lr=.inf`` is a config error); in particular
    ``reward_norm > 0``, so reward normalisation never divides by zero. The fields after
    ``hidden`` are the update-rule options; their defaults give A2C.
    """

    model_config = ConfigDict(allow_inf_nan=False)  # merged with StrictModel's settings

    batch_size: int = Field(60, ge=1, description="T_B: control steps per update")
    gamma: float = Field(0.99, ge=0, le=1)
    lr: float = Field(5e-4, gt=0, description="RMSprop learning rate")
    lr_decay: Literal["constant", "linear"] = "constant"
    lr_min: float = Field(0.0, ge=0)
    rms_alpha: float = Field(0.99, gt=0, lt=1)
    rms_eps: float = Field(1e-5, gt=0)
    rms_style: Literal["torch", "tf1"] = Field(
        "torch", description="RMSprop's conventions: torch (accumulator starts at 0, eps outside "
        "the square root) or tf1 (starts at 1, eps inside; the reference's TensorFlow code)")
    max_grad_norm: float = Field(40.0, gt=0, description="joint L2 clip over all agents")
    value_coef: float = Field(0.5, ge=0)
    entropy_coef: float = Field(0.05, ge=0)
    reward_norm: float = Field(5000.0, gt=0, description="rewards are divided by this")
    reward_clip: float = Field(-1.0, description="clip |r| after normalising; <= 0 is off")
    coop_gamma: float = Field(-1.0, le=1, description="spatial discount; < 0 = global reward")
    hidden: int = Field(64, ge=1, description="width of every layer and of the LSTM")
    init_gain: float = Field(1.0, gt=0, description="scale of the orthogonal initial weights (1: "
                             "the reference's PyTorch branch; 1.414...: its TensorFlow master)")
    lstm_biases: Literal[1, 2] = Field(
        1, description="bias vectors of each LSTM cell: 1, or 2 as the reference's nn.LSTMCell "
        "(the same forward pass; RMSprop moves the gates' bias twice as far and the clip's "
        "norm counts its gradient twice)")
    # -- the reference's rollout quirks (docs/algorithms.md, "Reference quirks")
    rollout_value: Literal["same_step", "second_step"] = Field(
        "same_step", description="the rollout value from the policy's own LSTM step, or from a "
        "second step on the same observation (the reference's quirk Q1)")
    batch_boundary: Literal["single_step", "double_step"] = Field(
        "single_step", description="double_step: the bootstrap call after a batch advances the "
        "acting state and the next update recomputes from the previous update's final state "
        "(the reference's quirk Q2); single_step: one state, stepped once")
    # -- the update rule (defaults: A2C, one pass, n-step returns)
    gae_lambda: float = Field(1.0, ge=0, le=1, description="GAE(lambda); 1 = n-step returns")
    epochs: int = Field(1, ge=1, description="K optimiser passes over each batch")
    minibatches: int = Field(1, ge=1, description="groups of env copies per pass (each keeps "
                             "its whole T_B-step sequence); must divide num_envs")
    clip_ratio: float = Field(0.0, ge=0, lt=1, description="PPO's clipped surrogate with this "
                              "epsilon; 0 = the plain policy gradient -log pi * A")
    value_clip: float = Field(0.0, ge=0, description="clip V - V_rollout to +-this in the value "
                              "loss (PPO); 0 = off")
    advantage_norm: bool = Field(False, description="standardise advantages per agent over "
                                 "the batch")
    entropy_decay: Literal["constant", "linear"] = Field(
        "constant", description="linear: entropy_coef falls to entropy_final at total_steps")
    entropy_final: float = Field(0.0, ge=0, description="entropy coefficient at the end")

    @property
    def single_pass(self) -> bool:
        """One optimiser step per batch on all of it (A2C's update; the rollout's graph can be
        reused)."""
        return self.epochs == 1 and self.minibatches == 1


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
    log_probs: torch.Tensor  # [T, B, N]  log pi_rollout of the taken actions

    def select(self, copies: torch.Tensor) -> Batch:
        """The batch of the env copies ``copies`` (int64 indices into ``B``), in that order."""
        def pick(x: torch.Tensor) -> torch.Tensor:
            return x.index_select(1, copies)

        h, c = self.start_state
        return Batch(pick(self.obs), pick(self.fingerprints), pick(self.first),
                     pick(self.actions), pick(self.rewards), pick(self.values), pick(self.done),
                     pick(self.next_obs), self.bootstrap.index_select(0, copies),
                     (pick(h), pick(c)), pick(self.log_probs))


class RolloutBuffer:
    """Preallocated storage for ``T`` steps of ``B`` copies (no allocation per step)."""

    def __init__(self, T: int, B: int, N: int, S: int, A: int,
                 device: torch.device | str = "cpu"):
        self.T = T
        f32 = {"dtype": torch.float32, "device": device}
        self.obs = torch.zeros(T, B, N, S, **f32)
        self.fingerprints = torch.zeros(T, B, N, A, **f32)
        self.first = torch.zeros(T, B, dtype=torch.bool, device=device)
        self.actions = torch.zeros(T, B, N, dtype=torch.int64, device=device)
        self.rewards = torch.zeros(T, B, N, **f32)
        self.values = torch.zeros(T, B, N, **f32)
        self.done = torch.zeros(T, B, dtype=torch.bool, device=device)
        self.next_obs = torch.zeros(T, B, N, S, **f32)
        self.log_probs = torch.zeros(T, B, N, **f32)

    def batch(self, bootstrap: torch.Tensor, start_state: State) -> Batch:
        return Batch(self.obs, self.fingerprints, self.first, self.actions, self.rewards,
                     self.values, self.done, self.next_obs, bootstrap, start_state,
                     self.log_probs)


def spatial_weights(distances: np.ndarray, coop_gamma: float) -> torch.Tensor:
    """Reward-sharing matrix ``W [N, N]``: agent ``i`` learns from ``sum_j W[i, j] r_j``.

    ``coop_gamma < 0``: every agent gets the global reward (``W = 1``). Otherwise
    ``W[i, j] = coop_gamma ** d(i, j)``, with unreachable agents (``d = -1``) left out
    (docs/algorithms.md, item 8). ``coop_gamma = 0`` is the purely local reward
    (``0 ** 0 = 1``); the reference crashes there.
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
    """All-n-step bootstrapped returns (docs/algorithms.md, item 9), ``[T, B, N]``.

    ``R_t = r~_t + gamma (1 - done_t) R_{t+1}``, with ``R_T = bootstrap``.
    """
    returns = torch.empty_like(rewards)
    running = bootstrap
    keep = (~done).to(rewards.dtype)[..., None]  # [T, B, 1]
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = rewards[t] + gamma * keep[t] * running
        returns[t] = running
    return returns


def gae_advantages(rewards: torch.Tensor, done: torch.Tensor, values: torch.Tensor,
                   bootstrap: torch.Tensor, gamma: float, lam: float
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimates and their returns, each ``[T, B, N]``.

    ``delta_t = r~_t + gamma (1 - done_t) V_{t+1} - V_t`` with ``V_T = bootstrap``, and
    ``A_t = delta_t + gamma lam (1 - done_t) A_{t+1}``; returns are ``A + V``. An episode end
    is terminal, as in :func:`nstep_returns`; ``lam = 1`` gives its returns exactly up to
    float rounding.
    """
    advantages = torch.empty_like(rewards)
    keep = (~done).to(rewards.dtype)[..., None]  # [T, B, 1]
    running = torch.zeros_like(bootstrap)
    next_value = bootstrap
    for t in range(rewards.shape[0] - 1, -1, -1):
        delta = rewards[t] + gamma * keep[t] * next_value - values[t]
        running = delta + gamma * lam * keep[t] * running
        advantages[t] = running
        next_value = values[t]
    return advantages, advantages + values


def normalize_advantages(advantages: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """``[T, B, N]`` advantages standardised per agent over the batch's ``T * B`` rows."""
    mean = advantages.mean(dim=(0, 1), keepdim=True)
    std = advantages.std(dim=(0, 1), keepdim=True, unbiased=False)
    return (advantages - mean) / (std + eps)


class A2CLearner:
    """Owns the optimiser; turns a :class:`Batch` into the update of every agent.

    Args:
        policy: the networked policy.
        config: the learner's hyper-parameters (A2C by default, PPO-style options).
        distances: hop distances ``[N, N]`` of the agent graph (reward sharing).
        total_steps: the run's budget (learning-rate and entropy schedules).
        seed: seeds the minibatch order (drawn afresh from ``(seed, env step, epoch)``, so a
            resumed run repeats it without extra state).
        steps_per_decision: control steps a decision is held for: ``config.gamma`` discounts
            one control step, so one held decision is discounted by ``gamma ** k`` and the
            horizon in seconds does not depend on the decision interval.
    """

    def __init__(self, policy: NetworkedPolicy, config: A2CConfig, distances: np.ndarray,
                 total_steps: int, seed: int = 0, steps_per_decision: int = 1):
        self.policy, self.config, self.total_steps, self.seed = policy, config, total_steps, seed
        self.gamma = config.gamma ** steps_per_decision
        self.optimizer = make_optimizer(policy.parameters(), config.rms_style, lr=config.lr,
                                        alpha=config.rms_alpha, eps=config.rms_eps)
        device = next(policy.parameters()).device
        self.weights = spatial_weights(distances, config.coop_gamma).to(device)  # [N, N]
        self._recompute_terms = None
        #: (h, c) after the last recomputed batch, detached, each [N, B, H] (None after an
        #: update on the rollout's own graph); the reference starts its next update there (Q2)
        self.recomputed_state: State | None = None
        self._optimizer_step = self.optimizer.step
        self._tensor_lr = False  # set by enable_compile
        # a 0-d tensor changed in place, so that a schedule does not recompile the loss
        self.entropy_coef = torch.tensor(float(config.entropy_coef))

    def set_progress(self, env_steps: int) -> float:
        """Apply the learning-rate and entropy schedules for ``env_steps`` done; returns the
        learning rate."""
        cfg = self.config
        lr = cfg.lr
        done = min(env_steps / self.total_steps, 1.0)
        if cfg.entropy_decay == "linear":
            self.entropy_coef.fill_(cfg.entropy_coef + (cfg.entropy_final - cfg.entropy_coef)
                                    * done)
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
        """Train on ``batch``: ``epochs`` passes of ``minibatches`` optimiser steps (one step by
        default); ``step`` (env steps) names the update in errors. Returns the logs, each the
        mean over the optimiser steps.

        ``tracked`` holds the rollout's own graph (:meth:`NetworkedPolicy.act_tracked`), usable
        by a single-pass update only; without it the batch is recomputed from its start state.
        """
        cfg = self.config
        if tracked is not None and not cfg.single_pass:
            raise ValueError("the rollout's graph serves one optimiser step; this update takes "
                             f"{cfg.epochs * cfg.minibatches}")
        with torch.no_grad():
            rewards = training_rewards(batch.rewards, self.weights, cfg.reward_norm,
                                       cfg.reward_clip)
            if cfg.gae_lambda == 1.0:  # A2C's n-step returns, exactly
                returns = nstep_returns(rewards, batch.done, batch.bootstrap, self.gamma)
                advantages = returns - batch.values
            else:
                advantages, returns = gae_advantages(rewards, batch.done, batch.values,
                                                     batch.bootstrap, self.gamma, cfg.gae_lambda)
            if cfg.advantage_norm:
                advantages = normalize_advantages(advantages)
        steps = []
        for epoch in range(cfg.epochs):
            for copies in self._minibatch_copies(batch.actions.shape[1], step, epoch):
                if copies is None:
                    part, ret, adv = batch, returns, advantages
                else:
                    part = batch.select(copies)
                    ret, adv = returns.index_select(1, copies), advantages.index_select(1, copies)
                steps.append(self._optimizer_step_on(part, ret, adv, tracked, step))
        logs = {k: float(np.mean([s[k] for s in steps])) for k in steps[0]}
        logs["entropy_coef"] = float(self.entropy_coef)
        return logs

    def _minibatch_copies(self, num_envs: int, step: int, epoch: int
                          ) -> list[torch.Tensor | None]:
        """The env copies of each minibatch of one pass (``[None]``: the whole batch)."""
        m = self.config.minibatches
        if m == 1:
            return [None]
        if num_envs % m:
            raise ValueError(f"minibatches={m} must divide the batch's {num_envs} env copies")
        gen = torch.Generator().manual_seed(self.seed * 1_000_003 + step * 101 + epoch)
        return list(torch.randperm(num_envs, generator=gen).view(m, -1))

    def _optimizer_step_on(self, batch: Batch, returns: torch.Tensor, advantages: torch.Tensor,
                           tracked: Evaluated | None, step: int) -> dict[str, float]:
        """Losses, checks, backward, clipping and one optimiser step on ``batch``."""
        cfg = self.config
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
        iteration, so raising here keeps the last checkpoint the last good one
        (docs/reliability.md, "Numerical faults").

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

    def recompute(self, batch: Batch) -> tuple[Evaluated, State]:
        """Re-run the batch from its start state (all agents, all steps) with autograd.

        Returns the loss inputs and the final ``(h, c)`` (detached, each ``[N, B, H]``).
        """
        T, B, N = batch.actions.shape
        out = self.policy.unroll(batch.obs, batch.fingerprints, batch.first, batch.start_state)
        chosen, entropy, values = self.policy.evaluate_actions(
            out.hidden, batch.actions.reshape(T * B, N))
        h, c = out.state
        return Evaluated(chosen, entropy, values, out.aux), (h.detach(), c.detach())

    def losses(self, batch: Batch, returns: torch.Tensor, advantages: torch.Tensor,
               tracked: Evaluated | None = None
               ) -> tuple[dict[str, torch.Tensor], dict[str, float]]:
        """Policy, value, entropy and protocol losses: per-agent means, summed over agents.

        Returns the loss terms (with autograd history) and scalar logs.
        """
        if tracked is None and self._recompute_terms is not None:
            terms, logs, final_state = self._recompute_terms(batch, returns, advantages, None,
                                                             self.entropy_coef)
        else:  # eager: the recomputed batch's per-step weight gradients in one product each
            with deferred_weight_grads(tracked is None):
                terms, logs, final_state = self._loss_tensors(batch, returns, advantages,
                                                              tracked, self.entropy_coef)
        self.recomputed_state = final_state
        return terms, {k: float(v) for k, v in logs.items()}

    def _loss_tensors(self, batch: Batch, returns: torch.Tensor, advantages: torch.Tensor,
                      tracked: Evaluated | None, entropy_coef: torch.Tensor
                      ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor], State | None]:
        """:meth:`losses` on tensors only (what :meth:`enable_compile` compiles), and the
        recomputed batch's final state (None with ``tracked``).

        Policy term: A2C's ``-log pi(a) A``, or with ``clip_ratio`` PPO's
        ``-min(rho A, clip(rho, 1 - eps, 1 + eps) A)``, ``rho = pi / pi_rollout``; both have
        the gradient ``-A grad log pi`` at ``rho = 1``. Value term: ``(R - V)^2``, with
        ``value_clip`` the larger of it and ``(R - V_clipped)^2``.
        """
        cfg = self.config
        T, B, N = batch.actions.shape
        ev, final_state = (tracked, None) if tracked is not None else self.recompute(batch)
        ret = returns.reshape(T * B, N).T  # [N, R]
        adv = advantages.reshape(T * B, N).T
        logs: dict[str, torch.Tensor] = {}
        if cfg.clip_ratio > 0:
            log_ratio = ev.log_prob - batch.log_probs.reshape(T * B, N).T  # [N, R]
            ratio = log_ratio.exp()
            clipped = ratio.clamp(1.0 - cfg.clip_ratio, 1.0 + cfg.clip_ratio)
            policy_loss = -torch.minimum(ratio * adv, clipped * adv).mean(dim=1).sum()
            with torch.no_grad():
                logs["approx_kl"] = ((ratio - 1.0) - log_ratio).mean()
                logs["clip_fraction"] = ((ratio - 1.0).abs() > cfg.clip_ratio).float().mean()
        else:
            policy_loss = -(ev.log_prob * adv).mean(dim=1).sum()
        value_err = (ret - ev.value) ** 2
        if cfg.value_clip > 0:
            old = batch.values.reshape(T * B, N).T
            near = old + (ev.value - old).clamp(-cfg.value_clip, cfg.value_clip)
            value_err = torch.maximum(value_err, (ret - near) ** 2)
        terms = {
            "policy_loss": policy_loss,
            "value_loss": cfg.value_coef * value_err.mean(dim=1).sum(),
            "entropy_loss": -entropy_coef * ev.entropy.mean(dim=1).sum(),
        }
        aux_loss, aux_logs = self.policy.protocol.auxiliary_loss(ev.aux, batch)
        if aux_loss.requires_grad:
            terms["imag_loss"] = aux_loss
        logs.update(aux_logs)
        logs["entropy"] = ev.entropy.detach().mean()
        return terms, logs, final_state
