"""The machinery every update rule shares, and the interface a new one fills in.

An update rule turns a rollout :class:`~netmarl.learners.batch.Batch` into optimiser steps on
every agent's parameters. :class:`UpdateRule` owns what all of them do the same way: the
optimiser (RMSprop, docs/algorithms.md), the reward sharing, the learning-rate and entropy
schedules, recomputing the batch with autograd (or using the rollout's own graph), the value,
entropy and protocol losses, the NaN checks, the joint gradient clip and the protocol's hook
after each step. A subclass says only what differs between rules (docs/extending.md, "An update
rule"):

* :meth:`UpdateRule.targets`: advantages and returns from the batch's shared rewards;
* :meth:`UpdateRule.parts`: the pieces of the batch each optimiser step trains on (default:
  one step on all of it);
* :meth:`UpdateRule.policy_loss` and :meth:`UpdateRule.value_error` (defaults: A2C's);
* ``Options``: its own settings (``--set update.KEY=VALUE``), and :meth:`steps_per_batch`.

Nothing here depends on the communication protocol.
"""

from __future__ import annotations

import functools
import math
import operator
from collections.abc import Callable, Iterator
from typing import ClassVar, Literal

import numpy as np
import torch
from pydantic import Field

from netmarl.algos.optim import clip_grad_norm, make_optimizer
from netmarl.algos.policy import Evaluated, NetworkedPolicy, State
from netmarl.config import StrictModel
from netmarl.learners.batch import Batch
from netmarl.learners.targets import spatial_weights, training_rewards
from netmarl.nn import allow_recompiles, deferred_weight_grads

__all__ = ["A2CConfig", "NoOptions", "UpdateRule", "NumericalError"]


class NumericalError(RuntimeError):
    """A NaN or infinity appeared in a loss term, a gradient or a parameter."""


class A2CConfig(StrictModel):
    """The actor-critic settings every update rule shares (the run config's ``a2c:``
    section; defaults: the reference CACC NeurComm config).

    Every number must be finite (``--set a2c.lr=.inf`` is a config error); in particular
    ``reward_norm > 0``, so reward normalisation never divides by zero.
    """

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
    entropy_decay: Literal["constant", "linear"] = Field(
        "constant", description="linear: entropy_coef falls to entropy_final at total_steps")
    entropy_final: float = Field(0.0, ge=0, description="entropy coefficient at the end")
    reward_norm: float = Field(5000.0, gt=0, description="rewards are divided by this")
    reward_clip: float = Field(-1.0, description="clip |r| after normalising; <= 0 is off")
    coop_gamma: float = Field(-1.0, le=1, description="spatial discount; < 0 = global reward")
    # -- the reference's rollout quirks (docs/algorithms.md, "Reference learner")
    rollout_value: Literal["same_step", "second_step"] = Field(
        "same_step", description="the rollout value from the policy's own LSTM step, or from a "
        "second step on the same observation (the reference's quirk Q1)")
    batch_boundary: Literal["single_step", "double_step"] = Field(
        "single_step", description="double_step: the bootstrap call after a batch advances the "
        "acting state and the next update recomputes from the previous update's final state "
        "(the reference's quirk Q2); single_step: one state, stepped once")


class NoOptions(StrictModel):
    """An update rule without settings of its own (any ``update.*`` key is refused)."""


class UpdateRule:
    """Owns the optimiser; turns a :class:`Batch` into the update of every agent.

    Args:
        policy: the networked policy.
        config: the shared actor-critic settings.
        distances: hop distances ``[N, N]`` of the agent graph (reward sharing).
        total_steps: the run's budget (learning-rate and entropy schedules).
        seed: seeds what a rule draws (the minibatch order), from ``(seed, env step, epoch)``,
            so a resumed run repeats it without extra state.
        steps_per_decision: control steps a decision is held for: ``config.gamma`` discounts
            one control step, so one held decision is discounted by ``gamma ** k`` and the
            horizon in seconds does not depend on the decision interval.
        options: the rule's own settings (an instance of its ``Options``; default: theirs).
    """

    #: the rule's own settings, validated from the run config's ``update:`` section
    Options: ClassVar[type[StrictModel]] = NoOptions

    def __init__(self, policy: NetworkedPolicy, config: A2CConfig, distances: np.ndarray,
                 total_steps: int, seed: int = 0, steps_per_decision: int = 1,
                 options: StrictModel | None = None):
        self.policy, self.config, self.total_steps, self.seed = policy, config, total_steps, seed
        self.options = self.Options() if options is None else options
        if not isinstance(self.options, self.Options):
            raise TypeError(f"{type(self).__name__} takes {self.Options.__name__} options, got "
                            f"{type(self.options).__name__}")
        self.gamma = config.gamma ** steps_per_decision
        self.optimizer = make_optimizer(policy.parameters(), config.rms_style, lr=config.lr,
                                        alpha=config.rms_alpha, eps=config.rms_eps)
        device = next(policy.parameters()).device
        self.weights = spatial_weights(distances, config.coop_gamma).to(device)  # [N, N]
        self._recompute_terms: Callable[..., tuple[dict[str, torch.Tensor], dict[str, torch.Tensor],
                                             State | None]] | None = None
        #: (h, c) after the last recomputed batch, detached, each [N, B, H] (None after an
        #: update on the rollout's own graph); the reference starts its next update there (Q2)
        self.recomputed_state: State | None = None
        self._optimizer_step: Callable[[], object] = self.optimizer.step
        self._tensor_lr = False  # set by enable_compile
        # a 0-d tensor changed in place, so that a schedule does not recompile the loss
        self.entropy_coef = torch.tensor(float(config.entropy_coef))

    # ------------------------------------------------------------------ what a rule says
    @classmethod
    def steps_per_batch(cls, options: StrictModel) -> int:
        """Optimiser steps per rollout batch under ``options`` (1: the rollout's own graph
        can serve the update)."""
        return 1

    @classmethod
    def check_run(cls, options: StrictModel, num_envs: int) -> None:
        """Raise ``ValueError`` (one line) if ``options`` cannot train ``num_envs`` copies."""

    def targets(self, batch: Batch, rewards: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(advantages, returns)``, each ``[T, B, N]``, from the shared normalised rewards
        ``[T, B, N]`` (computed without autograd)."""
        raise NotImplementedError(f"{type(self).__name__} must define targets()")

    def parts(self, batch: Batch, returns: torch.Tensor, advantages: torch.Tensor, step: int
              ) -> Iterator[tuple[Batch, torch.Tensor, torch.Tensor]]:
        """The ``(batch, returns, advantages)`` of each optimiser step, in order."""
        yield batch, returns, advantages

    def policy_loss(self, log_prob: torch.Tensor, batch: Batch, advantages: torch.Tensor,
                    logs: dict[str, torch.Tensor]) -> torch.Tensor:
        """The policy term from ``log pi(a) [N, R]`` and advantages ``[N, R]`` (``R = T B``):
        A2C's ``-log pi(a) A``, a per-agent mean summed over agents. May add to ``logs``."""
        return -(log_prob * advantages).mean(dim=1).sum()

    def value_error(self, value: torch.Tensor, batch: Batch, returns: torch.Tensor
                    ) -> torch.Tensor:
        """The squared value error ``[N, R]``: ``(R - V)^2``."""
        return (returns - value) ** 2

    # ------------------------------------------------------------------ shared machinery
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
        """Train on ``batch``: one optimiser step per :meth:`parts`; ``step`` (env steps)
        names the update in errors. Returns the logs, each the mean over the steps.

        ``tracked`` holds the rollout's own graph (:meth:`NetworkedPolicy.act_tracked`), usable
        by a rule with one step per batch only; without it the batch is recomputed from its
        start state.
        """
        cfg = self.config
        if tracked is not None and self.steps_per_batch(self.options) != 1:
            raise ValueError("the rollout's graph serves one optimiser step; this update takes "
                             f"{self.steps_per_batch(self.options)}")
        with torch.no_grad():
            rewards = training_rewards(batch.rewards, self.weights, cfg.reward_norm,
                                       cfg.reward_clip)
            advantages, returns = self.targets(batch, rewards)
        steps = [self._optimizer_step_on(part, ret, adv, tracked, step)
                 for part, ret, adv in self.parts(batch, returns, advantages, step)]
        logs = {k: float(np.mean([s[k] for s in steps])) for k in steps[0]}
        logs["entropy_coef"] = float(self.entropy_coef)
        return logs

    def _optimizer_step_on(self, batch: Batch, returns: torch.Tensor, advantages: torch.Tensor,
                           tracked: Evaluated | None, step: int) -> dict[str, float]:
        """Losses, checks, backward, clipping and one optimiser step on ``batch``."""
        terms, logs = self.losses(batch, returns, advantages, tracked)
        for name, value in terms.items():
            if not torch.isfinite(value):
                raise NumericalError(f"{name} is {value.item()} at env step {step}")
        loss: torch.Tensor = functools.reduce(operator.add, terms.values())
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = clip_grad_norm(self.policy.parameters(), self.config.max_grad_norm)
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
        recomputed batch's final state (None with ``tracked``)."""
        T, B, N = batch.actions.shape
        ev, final_state = (tracked, None) if tracked is not None else self.recompute(batch)
        ret = returns.reshape(T * B, N).T  # [N, R]
        adv = advantages.reshape(T * B, N).T
        logs: dict[str, torch.Tensor] = {}
        terms = {
            "policy_loss": self.policy_loss(ev.log_prob, batch, adv, logs),
            "value_loss": self.config.value_coef * self.value_error(ev.value, batch, ret)
            .mean(dim=1).sum(),
            "entropy_loss": -entropy_coef * ev.entropy.mean(dim=1).sum(),
        }
        aux_terms, aux_logs = self.policy.protocol.auxiliary_loss(ev.aux, batch)
        terms.update(aux_terms)  # the protocol's own loss terms, by the names it gives them
        logs.update(aux_logs)
        logs["entropy"] = ev.entropy.detach().mean()
        return terms, logs, final_state
