"""The networked actor-critic shared by every algorithm: protocol -> LSTM -> actor and critic.

Per agent ``i`` (docs/algorithms.md, items 4 and 5):

* LSTM: ``(h_{i,t}, c_{i,t}) = LSTMCell(x_{i,t}, (h, c)_{i,t-1} * (1 - first_t))`` where the
  protocol builds ``x_{i,t}`` and ``first_t`` marks the first step of an episode;
* actor: ``pi_i = softmax(FC(h_{i,t}))`` over the agent's valid actions;
* critic: ``V_i = FC([h_{i,t}, one-hot(a_{j,t}) for j in N_i])`` with the neighbours' *current*
  sampled actions.

Reference quirk Q1 (docs/algorithms.md, "Reference quirks") is fixed by default: the rollout's
value comes from the same hidden state as its policy, in one call, instead of a second LSTM step
on the same observation; ``rollout_value = "second_step"`` reproduces the quirk.

With ``model.share_weights`` every layer holds one set of weights for all agents and the LSTM
also reads the agent's one-hot identity (docs/algorithms.md, "Parameter sharing").

Shapes: ``T`` steps, ``B`` env copies, ``N`` agents, ``S`` = S_max, ``A`` = A_max, ``H`` hidden.
Environment-facing tensors are ``[T, B, N, *]``; inside, agent-first ``[N, T*B, *]``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn

from netmarl.algos.base import CommProtocol, ProtocolContext
from netmarl.nn import allow_recompiles, masked_log_softmax
from netmarl.nn.aot import AOTStep

__all__ = ["NetworkedPolicy", "Unrolled", "ActStep", "Evaluated"]

State = tuple[torch.Tensor, torch.Tensor]


@dataclass
class Unrolled:
    """Result of :meth:`NetworkedPolicy.unroll`."""

    hidden: torch.Tensor  # [N, T*B, H]  h_{i,t} for every step (agent-first)
    state: State  # final (h, c), each [N, B, H]
    aux: dict[str, torch.Tensor]  # protocol outputs stacked over time, [T, ...]


@dataclass
class Evaluated:
    """What the A2C losses need for a batch, agent-first ``[N, R]`` (with autograd history)."""

    log_prob: torch.Tensor  # [N, R] log pi of the taken actions
    entropy: torch.Tensor  # [N, R]
    value: torch.Tensor  # [N, R]
    aux: dict[str, torch.Tensor]  # protocol outputs stacked over time, [T, ...]


@dataclass
class ActStep:
    """One rollout decision for every copy and agent."""

    actions: torch.Tensor  # [B, N] int64
    probs: torch.Tensor  # [B, N, A]  (zero on invalid actions)
    log_prob: torch.Tensor  # [B, N]
    value: torch.Tensor  # [B, N]
    state: State  # (h, c) after this step, each [N, B, H]


def _entropy(probs: torch.Tensor, logp: torch.Tensor) -> torch.Tensor:
    """``-sum p log p`` over the last axis, with ``0 log 0 = 0`` for masked actions.

    ``logp`` is ``-inf`` there; it is replaced *before* the product so that the backward pass
    never forms ``0 * -inf`` (NaN).
    """
    return -(probs * torch.where(probs > 0, logp, torch.zeros_like(logp))).sum(-1)


def to_agent_first(x: torch.Tensor) -> torch.Tensor:
    """``[T, B, N, F] -> [N, T*B, F]``."""
    t, b, n, f = x.shape
    return x.permute(2, 0, 1, 3).reshape(n, t * b, f)


class NetworkedPolicy(nn.Module):
    """All agents' actor-critics in one module; per-agent weights are stacked (or shared).

    Args:
        ctx: sizes, masks and the communication graph.
        protocol: the algorithm's communication protocol (built on the same ``ctx``).
    """

    _last_action: torch.Tensor  # [N, 1] each agent's largest action index (a buffer)

    def __init__(self, ctx: ProtocolContext, protocol: CommProtocol,
                 rollout_value: str = "same_step"):
        super().__init__()
        if rollout_value not in ("same_step", "second_step"):
            raise ValueError(f"rollout_value must be 'same_step' or 'second_step', got "
                             f"{rollout_value!r}")
        self.ctx, self.protocol = ctx, protocol
        #: "second_step": the rollout value (advantages, bootstrap) comes from a second LSTM
        #: step on the same observation, as the reference's value call (quirk Q1)
        self.rollout_value = rollout_value
        n, h, a = ctx.n_agents, ctx.hidden, ctx.n_actions
        split = protocol.static_size if protocol.combine == "concat" else None
        self.lstm = ctx.lstm_cell(protocol.lstm_input_size, in_mask=protocol.lstm_in_mask(),
                                  input_split=split)
        self.actor = ctx.linear(h, a, out_mask=ctx.action_mask)
        critic_mask = torch.cat([torch.ones(n, h, dtype=torch.bool),
                                 ctx.neighborhood_mask(ctx.action_mask, include_self=False)], 1)
        self.critic = ctx.linear(h + ctx.max_degree * a, 1, in_mask=critic_mask)
        sizes = torch.as_tensor(ctx.spec.action_sizes)
        self.register_buffer("_last_action", (sizes - 1)[:, None], persistent=False)  # [N, 1]
        self._compiled_step: Callable[..., tuple] | None = None  # as _decide_tensors
        self._compiled_act: AOTStep | None = None

    def _apply(self, fn, *args, **kwargs):
        """``.to(device)`` and friends move the context's tensors too (masks, neighbour
        tables), so the whole policy lives on one device."""
        out = super()._apply(fn, *args, **kwargs)
        self.ctx.apply(fn)
        return out

    def enable_compile(self) -> None:
        """Run every rollout step through ``torch.compile`` (inductor; needs a C++ compiler).

        Same results as eager up to float rounding; the first steps pay the compilation
        (tens of seconds for each new batch shape).
        """
        allow_recompiles()
        self._compiled_step = torch.compile(self._decide_tensors, dynamic=False)
        # Acting without autograd (every rollout step when the update recomputes the batch,
        # and the bootstrap values) is compiled ahead of time (AOTInductor): no guards to check
        # per call, 1.3-1.5x faster per step at B = 1 than torch.compile's C++-wrapped step
        # (benchmarks/bench.py act-step), which stays as its fallback. The step with autograd
        # keeps torch.compile (the AOT library has no backward).
        self._compiled_act = AOTStep(self, self._decide_tensors, fallback=torch.compile(
            self._decide_tensors, dynamic=False, options={"cpp_wrapper": True}))

    # ------------------------------------------------------------------ recurrent trunk
    def initial_state(self, num_envs: int) -> State:
        zeros = torch.zeros(self.ctx.n_agents, num_envs, self.ctx.hidden,
                            device=self.ctx.device)
        return zeros, zeros.clone()

    def unroll(self, obs: torch.Tensor, fingerprints: torch.Tensor, first: torch.Tensor,
               state: State, mask_messages: bool = True) -> Unrolled:
        """Run the trunk over ``T`` steps.

        Args:
            obs: ``[T, B, N, S]`` own states.
            fingerprints: ``[T, B, N, A]`` every agent's policy of the previous step.
            first: ``[T, B]`` bool, True where a step starts an episode (state is zeroed).
            state: ``(h, c)`` before the first step, each ``[N, B, H]``.
            mask_messages: messages are built from the zeroed state where an episode starts;
                False builds them from the state before zeroing, as the reference does (its
                quirk Q3, visible only in its second value step, Q1).
        """
        T, B, N, _ = obs.shape
        if N != self.ctx.n_agents or obs.shape[-1] != self.ctx.obs_dim:
            raise ValueError(f"obs must be [T, B, N={self.ctx.n_agents}, S={self.ctx.obs_dim}]"
                             f", got {tuple(obs.shape)}")
        enc = self.protocol.encode(to_agent_first(obs), to_agent_first(fingerprints))
        static_gates = self.lstm.block_gates(self.lstm.gate_bias, enc.static, 0)
        static_gates = static_gates.view(N, T, B, -1)  # [N, T, B, 4H]
        # unbind, not static_gates[:, t]: one backward node stacks the T step gradients, where
        # T selects would each zero-fill and add a gradient of the full [N, T, B, 4H] tensor.
        gate_steps = static_gates.unbind(1)  # T x [N, B, 4H]
        extras = {k: v.view(N, T, B, *v.shape[2:]).unbind(1)  # name -> T x [N, B, *]
                  for k, v in enc.extras.items()}
        keep = (~first).to(obs.dtype)[:, None, :, None]  # [T, 1, B, 1]
        # Eager: zero the state only where an episode starts (fewer tiny ops). Compiled: always
        # (the multiply fuses away, and a data-dependent branch would split the graph).
        always = torch.compiler.is_compiling()
        starts = [True] * T if always else first.any(dim=1).tolist()
        h, c = state
        hiddens, aux_steps = [], []
        for t in range(T):
            sent = h
            if starts[t]:
                h, c = h * keep[t], c * keep[t]
            gates = gate_steps[t]
            if self.protocol.dynamic_size:
                dyn, aux = self.protocol.message({k: v[t] for k, v in extras.items()},
                                                 h if mask_messages else sent)
                # "sum": the same block as the static part
                gates = self.lstm.block_gates(gates, dyn, -1)
                aux_steps.append(aux)
            h, c = self.lstm(None, (h, c), gates_x=gates)
            hiddens.append(h)
        hidden = torch.stack(hiddens, dim=1).view(N, T * B, -1)  # [N, T*B, H]
        aux = {k: torch.stack([s[k] for s in aux_steps]) for k in (aux_steps[0] if aux_steps
                                                                   else {})}
        return Unrolled(hidden, (h, c), aux)

    # ------------------------------------------------------------------ heads
    def log_probs(self, hidden: torch.Tensor) -> torch.Tensor:
        """``hidden [N, R, H] -> log pi [N, R, A]`` (``-inf`` on invalid actions)."""
        return masked_log_softmax(self.actor(hidden), self.ctx.action_mask[:, None, :])

    def values(self, hidden: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``hidden [N, R, H]``, ``actions [R, N]`` -> ``V [N, R]`` (neighbours' actions)."""
        onehot = nn.functional.one_hot(actions.T, self.ctx.n_actions).to(hidden.dtype)
        return self.critic(torch.cat([hidden, self.ctx.gather(onehot)], dim=-1)).squeeze(-1)

    def evaluate_actions(self, hidden: torch.Tensor, actions: torch.Tensor
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Log-probability, entropy and value of ``actions [R, N]`` under ``hidden [N, R, H]``.

        Returns:
            ``log_prob [N, R]``, ``entropy [N, R]``, ``value [N, R]``.
        """
        logp = self.log_probs(hidden)  # [N, R, A]
        chosen = logp.gather(-1, actions.T[..., None]).squeeze(-1)
        probs = logp.exp()
        entropy = _entropy(probs, logp)
        return chosen, entropy, self.values(hidden, actions)

    # ------------------------------------------------------------------ acting
    def _decide(self, obs: torch.Tensor, fingerprints: torch.Tensor, first: torch.Tensor,
                state: State, generator: torch.Generator | None, greedy: bool
                ) -> tuple[ActStep, Evaluated]:
        # The uniform draw stays outside the (optionally compiled) step: one generator stream.
        u = None if greedy else torch.rand(self.ctx.n_agents, obs.shape[0], 1,
                                           generator=generator)  # [N, B, 1]
        if u is not None and u.device != obs.device:  # the stream is the CPU's on every device
            u = u.to(obs.device)
        fn = (self._compiled_step if torch.is_grad_enabled() else self._compiled_act
              ) or self._decide_tensors
        actions, probs, chosen, value, rollout_value, entropy, h, c, aux = fn(
            obs, fingerprints, first, state[0], state[1], u)
        # probs contiguous: they are the next step's fingerprints, and a compiled step
        # specialises on input strides (a view here would double its compilations)
        step = ActStep(actions.T.contiguous(), probs.transpose(0, 1).contiguous(),
                       chosen.detach().T, rollout_value.T, (h, c))  # state keeps its graph
        return step, Evaluated(chosen, entropy, value, aux)

    def _decide_tensors(self, obs: torch.Tensor, fingerprints: torch.Tensor,
                        first: torch.Tensor, h: torch.Tensor, c: torch.Tensor,
                        u: torch.Tensor | None) -> tuple:
        """One step on tensors only (what :meth:`compile` compiles).

        ``u [N, B, 1]`` uniforms for inverse-CDF sampling, or None for the arg-max. Returns
        ``actions [N, B]``, ``probs [N, B, A]``, ``log_prob, value, rollout_value, entropy
        [N, B]`` (``value`` keeps its graph for the losses; ``rollout_value``, detached, is the
        one stored for the advantages), the new ``h, c [N, B, H]`` and the protocol's
        auxiliary outputs of this step.
        """
        out = self.unroll(obs[None], fingerprints[None], first[None], (h, c))
        logp = self.log_probs(out.hidden)  # [N, B, A]
        with torch.no_grad():
            probs = logp.exp()
            if u is None:
                actions = probs.argmax(dim=-1)  # [N, B]
            else:  # inverse-CDF sampling: one uniform per agent and copy
                actions = (probs.cumsum(dim=-1) < u).sum(dim=-1)
                actions = torch.minimum(actions, self._last_action)  # rounding guard
        value = self.values(out.hidden, actions.T)  # [N, B]
        chosen = logp.gather(-1, actions[..., None]).squeeze(-1)  # [N, B]
        entropy = _entropy(logp.exp() if torch.is_grad_enabled() else probs, logp)
        h_new, c_new = out.state
        rollout_value = value.detach()
        if self.rollout_value == "second_step":  # quirk Q1: the state has consumed obs once
            with torch.no_grad():
                again = self.unroll(obs[None], fingerprints[None], first[None], out.state,
                                    mask_messages=False)
                rollout_value = self.values(again.hidden, actions.T)
        return (actions, probs, chosen, value, rollout_value, entropy, h_new, c_new,
                {k: v[0] for k, v in out.aux.items()})

    @torch.no_grad()
    def act(self, obs: torch.Tensor, fingerprints: torch.Tensor, first: torch.Tensor,
            state: State, generator: torch.Generator | None = None, greedy: bool = False
            ) -> ActStep:
        """One decision: ``obs [B, N, S]``, ``fingerprints [B, N, A]``, ``first [B]``.

        Actions are sampled (``greedy=False``) or the arg-max (CACC evaluation,
        docs/algorithms.md, "Evaluation").
        """
        return self._decide(obs, fingerprints, first, state, generator, greedy)[0]

    def act_tracked(self, obs: torch.Tensor, fingerprints: torch.Tensor, first: torch.Tensor,
                    state: State, generator: torch.Generator | None = None
                    ) -> tuple[ActStep, Evaluated]:
        """:meth:`act` that also keeps the autograd graph of this step (``[N, B]`` terms).

        A2C is on-policy with one update per batch, so the rollout's forward pass *is* the
        training forward pass: keeping its graph saves recomputing the batch (the reference's
        "training recomputation", docs/algorithms.md, item 12) and gives the same gradients.
        """
        return self._decide(obs, fingerprints, first, state, generator, greedy=False)
