"""The factory behind ``netmarl.envs.make("cacc_catchup" | "cacc_slowdown", ...)``.

It chooses between the two CACC backends, so it sits above both: :mod:`netmarl.envs.cacc` (the
numpy reference) knows nothing of torch, and :mod:`netmarl.envs.cacc_torch` builds on it.
"""

from __future__ import annotations

from typing import Any

from netmarl.envs.base import BatchedEnv
from netmarl.envs.cacc import CACCEnv, cacc_config

__all__ = ["make_cacc"]


def make_cacc(name: str, num_envs: int = 1, mode: str = "train", autoreset: bool = True,
              device: Any = None, **overrides: Any) -> BatchedEnv:
    """The numpy platoons of scenario ``name``, or with ``backend=torch`` the torch ones on
    ``device`` (torch is imported only then)."""
    cfg = cacc_config(name, **overrides)
    if cfg.backend == "torch":
        from netmarl.envs.cacc_torch import TorchCACCEnv

        return TorchCACCEnv(cfg, num_envs=num_envs, mode=mode, autoreset=autoreset,
                            device=device)
    return CACCEnv(cfg, num_envs=num_envs, mode=mode, autoreset=autoreset)
