"""ImagComm: predictive communication by imagination (paper sections 4.3-4.4, App. B;
docs/algorithms.md, "ImagComm in detail" for the concrete architecture, "ImagComm readings" for
the readings chosen).

PROTOCOL, per agent ``j`` at step ``t`` (all widths 64), on top of NeurComm::

    e_s,j        = relu(FC([s_{j,t}, s_{N_j,t}]))           NeurComm's state encoder (A2)
    z_j^0        = f_j = tanh(FC_f([e_s,j, h_{j,t-1}]))     abstract state s^_{j,t}    (A1)
    z_j^tau      = W^_j(z_j^{tau-1}) = tanh(FC_2(relu(FC_1(z))))   tau = 1..k          (A5, A14)
    b_{j,t}      = [z_j^1, ..., z_j^k]                        predictive message (k = 1: 64)
    e_b,i        = relu(FC_b([b_{j,t} for j in N_i]))         receiver side
    LSTM input_i = [e_s,i, e_p,i, e_m,i, e_b,i]                (256 for k = 1)

Imagination loss (6c) for agent ``i``, on the same batch and in the same optimiser step as the
RL losses (A8)::

    target_{i,t+tau} = g_i(s_{i,t+tau}) = tanh(FC_g(s_{i,t+tau}))          (A3: embedding)
    L_imag,i = alpha * sqrt(mean over (t, b, tau, dims) of (z_i^tau - target)^2)   (A6: RMSE)

Options (documented readings of the paper's ambiguities):

* ``imag_weight`` alpha (1 for Grid and CACC, 0.1 for Monaco);
* ``target``: ``"embedding"`` (default) or ``"raw"`` (predict the raw next state through a
  linear decoder; loss over each agent's real state entries only);
* ``detach_target``: stop gradients into ``g`` (A4). Off by default, as written; the batch
  variance of the target is logged (``imag_target_var``) to detect the collapsed solution
  (``g`` constant, where the messages carry nothing);
* ``target: "abstract"``: the self-predictive target of representation learning. Agent ``i``'s
  prediction of step ``t + tau`` targets its own abstract state there,
  ``z^0_{i,t+tau} = tanh(FC_f([e_s(s_{V_i,t+tau}), h_{i,t+tau-1}]))``, computed without
  gradient by a slowly moving copy of the state encoder and of ``f`` (``target_ema`` tau_ema:
  ``theta' <- tau_ema theta' + (1 - tau_ema) theta`` after every optimiser step; 0 = the online
  weights). Predictions of the batch's last step have no target inside the batch and are left
  out;
* ``normalize_target``: standardise every target feature per agent over the batch's rows (with
  the gradient through the statistics when ``g`` is trained): a target of unit variance cannot
  collapse to a constant;
* ``imagination_steps`` k >= 1 (A14) and ``coupling``: ``"local"`` rolls each agent's world
  model on its own abstract state, exactly A14. A local roll adds no graph reach, so k > 1
  predicts further in time but carries no farther information than k = 1. ``"neighbors"`` feeds
  every roll after the first with the mean of the neighbours' previous roll, so the message of
  agent j reaches k hops around j: distant information arrives earlier, as the paper's
  Proposition 1 argues (``tests/test_propagation.py`` derives and checks the exact delays).
  For k = 1 the two are identical.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import torch
from pydantic import Field, model_validator

from netmarl.algos.base import ProtocolContext
from netmarl.algos.neurcomm import NeurComm
from netmarl.algos.policy import to_agent_first
from netmarl.config import StrictModel


class ImagCommOptions(StrictModel):
    imag_weight: float = Field(1.0, ge=0, description="alpha of loss (6c)")
    target: Literal["embedding", "raw", "abstract"] = "embedding"
    detach_target: bool = False
    target_ema: float = Field(0.0, ge=0, lt=1, description="decay of the abstract target's "
                              "slowly moving weights (0: the online weights, no gradient)")
    normalize_target: bool = Field(False, description="standardise each target feature per "
                                   "agent over the batch")
    imagination_steps: int = Field(1, ge=1, le=16, description="k of b = s^_{t+1..t+k}")
    coupling: Literal["local", "neighbors"] = "local"

    @model_validator(mode="after")
    def _check(self) -> ImagCommOptions:
        if self.target_ema > 0 and self.target != "abstract":
            raise ValueError("target_ema applies to target='abstract' only")
        return self


class ImagComm(NeurComm):
    Options = ImagCommOptions
    options: ImagCommOptions
    metrics = ("imag_loss", "imag_rmse", "imag_target_var")
    # the slow target weights (registered buffers, where target_ema > 0)
    _slow_state_weight: torch.Tensor
    _slow_state_bias: torch.Tensor
    _slow_abstract_weight: torch.Tensor
    _slow_abstract_bias: torch.Tensor

    @classmethod
    def information_delay(cls, d: int, options: ImagCommOptions) -> float:
        """One-step imagination brings 2-hop states at once (``max(d - 2, 0)``); k-step rolls
        coupled to the neighbours reach k + 1 hops in the same step and k more per step."""
        k = options.imagination_steps
        if options.coupling == "local" or k == 1:
            return max(d - 2, 0)
        return max(math.ceil((d - k - 1) / k), 0)

    def __init__(self, ctx: ProtocolContext, options: ImagCommOptions):
        super().__init__(ctx, options)
        h, s = ctx.hidden, ctx.obs_dim
        k = options.imagination_steps
        self.k = k
        self.abstract = ctx.linear(2 * h, h)  # f_j
        self.world_1 = ctx.linear(h, h)  # W^ hidden layer
        self.world_2 = ctx.linear(h, h)  # W^ output layer
        self.coupled_1 = (ctx.linear(2 * h, h)
                          if options.coupling == "neighbors" and k > 1 else None)
        raw = options.target == "raw"
        self.decoder = ctx.linear(h, s, out_mask=ctx.obs_mask) if raw else None
        self.target_encoder = None if raw else ctx.linear(s, h, in_mask=ctx.obs_mask)  # g_i
        width = s if raw else h
        self.belief_encoder = ctx.message_encoder(k * width)  # receiver side of b_{N_i}
        self.dynamic_size = 2 * h  # [e_m, e_b]
        self.abstract_target = options.target == "abstract"
        if self.abstract_target and options.target_ema > 0:  # theta' of the slow target
            for name, layer in (("state", self.state_encoder), ("abstract", self.abstract)):
                self.register_buffer(f"_slow_{name}_weight", layer.weight.detach().clone())
                self.register_buffer(f"_slow_{name}_bias", layer.bias.detach().clone())

    # ------------------------------------------------------------------ phase A: imagine
    def imagine(self, e_s: torch.Tensor, h_prev: torch.Tensor) -> torch.Tensor:
        """Every agent's k predictions ``[k, N, B, F]`` from ``e_s, h_prev [N, B, H]``."""
        z = torch.tanh(self.abstract(torch.cat([e_s, h_prev], dim=-1)))  # s^_{j,t}
        preds = []
        for tau in range(self.k):
            if tau > 0 and self.coupled_1 is not None:
                hidden = self.coupled_1(torch.cat([z, self.ctx.neighbor_mean(z)], dim=-1))
            else:
                hidden = self.world_1(z)
            z = torch.tanh(self.world_2(torch.relu(hidden)))  # s^_{j,t+tau+1}
            preds.append(self.decoder(z) if self.decoder is not None else z)
        return torch.stack(preds)

    # ------------------------------------------------------------------ phases B and C
    def message(self, extras: dict[str, torch.Tensor], h_prev: torch.Tensor
                ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        preds = self.imagine(extras["e_s"], h_prev)  # [k, N, B, F]
        k, n, b, f = preds.shape
        beliefs = preds.permute(1, 2, 0, 3).reshape(n, b, k * f)  # b_{j,t}
        e_b = torch.relu(self.belief_encoder(self.ctx.gather(beliefs)))
        aux = {"imagined": preds}
        if self.abstract_target:  # h_{t-1}: the abstract target of step t needs it
            aux["h_prev"] = h_prev
        return torch.cat([self.encode_messages(h_prev), e_b], dim=-1), aux

    # ------------------------------------------------------------------ loss (6c)
    def imagination_targets(self, batch: Any, aux: dict[str, torch.Tensor]) -> torch.Tensor:
        """Targets ``[N, L, B, F]``: entry ``u`` is what a prediction one step ahead made at
        step ``u`` aims at (the state reached by step ``u``). ``L = T`` for the embedding and
        raw targets; ``L = T - 1`` for the abstract one, whose last target lies after the
        batch."""
        if self.abstract_target:
            x = self._abstract_states(batch.obs[1:], aux["h_prev"][1:])
        else:
            x = to_agent_first(batch.next_obs)  # [N, T*B, S]
            if self.target_encoder is not None:
                x = torch.tanh(self.target_encoder(x))
                if self.options.detach_target:
                    x = x.detach()
        if self.options.normalize_target:
            x = (x - x.mean(dim=1, keepdim=True)) / (x.std(dim=1, keepdim=True) + 1e-5)
        n, rows, f = x.shape
        b = batch.next_obs.shape[1]
        return x.view(n, rows // b, b, f)

    @torch.no_grad()
    def _abstract_states(self, obs: torch.Tensor, h_prev: torch.Tensor) -> torch.Tensor:
        """``z^0 = tanh(FC_f([e_s(s_V), h_prev]))`` of the slow (or online) weights, without
        gradient: ``obs [L, B, N, S]``, ``h_prev [L, N, B, H]`` -> ``[N, L*B, H]``."""
        n, h = self.ctx.n_agents, self.ctx.hidden
        if self.options.target_ema > 0:
            w_s, b_s = self._slow_state_weight, self._slow_state_bias
            w_f, b_f = self._slow_abstract_weight, self._slow_abstract_bias
        else:
            w_s, b_s = self.state_encoder.weight, self.state_encoder.bias
            w_f, b_f = self.abstract.weight, self.abstract.bias
        states = self.ctx.neighborhood_states(to_agent_first(obs))
        e_s = torch.relu(self.state_encoder.map(states, w_s, b_s))  # [N, L*B, H]
        hidden = h_prev.permute(1, 0, 2, 3).reshape(n, -1, h)  # [N, L*B, H]
        return torch.tanh(self.abstract.map(torch.cat([e_s, hidden], dim=-1), w_f, b_f))

    @torch.no_grad()
    def after_update(self, policy: torch.nn.Module) -> None:
        """Move the slow target weights towards the online ones (``target_ema``)."""
        tau = self.options.target_ema
        if not (self.abstract_target and tau > 0):
            return
        for name, layer in (("state", self.state_encoder), ("abstract", self.abstract)):
            getattr(self, f"_slow_{name}_weight").lerp_(layer.weight, 1.0 - tau)
            getattr(self, f"_slow_{name}_bias").lerp_(layer.bias, 1.0 - tau)

    def auxiliary_loss(self, aux: dict[str, torch.Tensor], batch: Any
                       ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """``imag_loss`` = alpha * sum_i RMSE_i over every prediction whose target lies inside
        the batch; logs ``imag_rmse``, ``imag_sse`` and ``imag_target_var``."""
        preds = aux["imagined"]  # [T, k, N, B, F]
        targets = self.imagination_targets(batch, aux)  # [N, L, B, F]
        T = targets.shape[1]
        dims = (self.ctx.obs_mask.to(preds.dtype)[:, None, :] if self.decoder is not None
                else preds.new_ones(self.ctx.n_agents, 1, preds.shape[-1]))  # [N, 1, F]
        sq_sum = preds.new_zeros(self.ctx.n_agents)
        count = preds.new_zeros(self.ctx.n_agents)
        # the abstract target of s_{t+tau+1} is read in the next episode's first step's
        # place when step t + tau ends an episode: one more step must not end it
        lag = 1 if self.abstract_target else 0
        for tau in range(min(self.k, T)):
            # prediction z^{tau+1} made at t targets s_{t+tau+1} = targets[:, t + tau]
            valid = self._valid_rows(batch.done, tau + lag)[: T - tau]  # [T - tau, B]
            err = (preds[: T - tau, tau] - targets[:, tau:].transpose(0, 1)) ** 2  # [T-tau,N,B,F]
            w = valid[:, None, :, None] * dims[None]  # [T-tau, N, B, F]
            sq_sum = sq_sum + (err * w).sum(dim=(0, 2, 3))
            count = count + w.expand_as(err).sum(dim=(0, 2, 3))
        rmse = torch.sqrt(sq_sum / count.clamp(min=1) + 1e-12)  # [N]
        loss = self.options.imag_weight * rmse.sum()
        with torch.no_grad():
            logs = {"imag_rmse": rmse.mean(),
                    "imag_sse": sq_sum.sum() / count.clamp(min=1).mean(),
                    "imag_target_var": targets.reshape(self.ctx.n_agents, -1,
                                                       targets.shape[-1]).var(dim=1).mean()}
        return {"imag_loss": loss}, logs

    @staticmethod
    def _valid_rows(done: torch.Tensor, tau: int) -> torch.Tensor:
        """``[T - tau, B]``: 1 where steps ``t .. t+tau-1`` end no episode (target in reach)."""
        T = done.shape[0]
        ok = torch.ones(T - tau, done.shape[1], device=done.device)
        for lag in range(tau):
            ok = ok * (1.0 - done[lag: T - tau + lag].to(ok.dtype))
        return ok
