"""Moving a step's and a checkpoint's arrays between numpy, the host and the training device.

The trainer uploads an env step's arrays to its device in one host-to-device copy: each array's
bytes padded to 8 (:func:`padded_bytes`), concatenated, copied once and split back into typed
tensors there (:func:`unpack`). Checkpoints hold tensors only (they load with
``weights_only=True``), so an env's numpy state goes in as tensors and comes back as arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

__all__ = ["to_tensors", "to_numpy", "on_cpu", "host_arrays", "padded_bytes", "unpack"]

#: numpy dtypes an env returns -> torch dtypes (for :func:`unpack`)
TORCH_DTYPES = {np.dtype(np.float32): torch.float32, np.dtype(np.float64): torch.float64,
                np.dtype(np.bool_): torch.bool, np.dtype(np.int64): torch.int64}


def to_tensors(value: Any) -> Any:
    """numpy arrays -> tensors (copies), recursively through dicts."""
    if isinstance(value, np.ndarray):
        return torch.from_numpy(value.copy())
    if isinstance(value, dict):
        return {k: to_tensors(v) for k, v in value.items()}
    return value


def to_numpy(value: Any) -> Any:
    """CPU tensors -> numpy arrays (sharing memory), recursively through dicts; the inverse of
    :func:`to_tensors`."""
    if isinstance(value, torch.Tensor):
        return value.numpy()
    if isinstance(value, dict):
        return {k: to_numpy(v) for k, v in value.items()}
    return value


def on_cpu(value: Any) -> Any:
    """Every tensor in a nested state (dicts, lists, tuples) detached and moved to the CPU."""
    if isinstance(value, torch.Tensor):
        return value.detach().cpu()
    if isinstance(value, dict):
        return {k: on_cpu(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(on_cpu(v) for v in value)
    return value


def host_arrays(info: dict[str, Any], done: Any) -> dict[str, np.ndarray]:
    """What the episode accounting reads of a step, as numpy (a torch env's tensors are
    copied to the host here)."""
    def host(x: Any) -> np.ndarray:
        return x.cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)

    out = {"done": host(done), "global_reward": host(info["global_reward"]),
           "episode_seed": host(info["episode_seed"])}
    if "collided" in info:
        out["collided"] = host(info["collided"])
    return out


def padded_bytes(a: np.ndarray) -> np.ndarray:
    """``a``'s bytes (a C-contiguous array), zero-padded to a multiple of 8 so that every
    packed part is aligned."""
    raw = a.reshape(-1).view(np.uint8)
    return np.concatenate([raw, np.zeros(-raw.size % 8, dtype=np.uint8)])


def unpack(packed: torch.Tensor, like: list[np.ndarray]) -> list[torch.Tensor]:
    """Split the concatenated :func:`padded_bytes` of ``like`` (a uint8 tensor on any device)
    into tensors shaped and typed as ``like``, views of ``packed``."""
    out, start = [], 0
    for a in like:
        part = packed[start: start + a.nbytes]
        out.append(part.view(TORCH_DTYPES[a.dtype]).view(a.shape))
        start += a.nbytes + (-a.nbytes % 8)
    return out
