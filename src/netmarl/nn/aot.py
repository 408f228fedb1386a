"""Ahead-of-time compiled inference steps that read a module's live parameters.

``torch.compile`` re-checks its guards (tensor shapes, strides, module attributes, grad mode)
on every call and then calls its kernels from a Python or C++ wrapper: at B = 1 a CACC acting
step is a few dozen tiny kernels, and this per-call machinery costs about as much as the
arithmetic. AOTInductor (``torch.export`` + ``torch._inductor.aoti_compile_and_package``)
compiles the same step into a shared library once, with no guards to evaluate
(``python benchmarks/bench.py act-step`` measures the two side by side).

The module's parameters and buffers are *inputs* of the exported step, passed on every call,
not constants of the library: inductor inlines and folds constants (small ones become literals in
the generated code), which would freeze the weights at their values at export time. As inputs,
every change (the optimiser's in-place step, ``load_state_dict``, a replaced parameter) is seen
by the next call.

Only for calls without autograd: the library has no backward.
"""

from __future__ import annotations

import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
import torch.utils._pytree as pytree
from torch import nn

__all__ = ["AOTStep"]


class _Bound(nn.Module):
    """``forward(*args) = fn(*args)``, with ``owner`` (whose method ``fn`` is) as a submodule."""

    def __init__(self, owner: nn.Module, fn: Callable[..., Any]):
        super().__init__()
        self.owner, self.fn = owner, fn

    def forward(self, *args: Any) -> Any:
        return self.fn(*args)


class _Functional(nn.Module):
    """``forward(tensors, *args)``: ``bound(*args)`` with its parameters and buffers replaced by
    ``tensors`` (in ``names`` order), so that the export sees them as inputs."""

    def __init__(self, bound: _Bound, names: list[str]):
        super().__init__()
        self.bound, self.names = bound, names

    def forward(self, tensors: tuple[torch.Tensor, ...], *args: Any) -> Any:
        return torch.func.functional_call(self.bound, dict(zip(self.names, tensors)), args,
                                          strict=True)


class _Library:
    """A loaded AOTInductor package called on flat tensor lists.

    ``AOTICompiledModel.__call__`` parses its input and output tree specs from JSON and
    flattens the arguments on every call: about a tenth of a B = 1 ImagComm step (666 against
    590 us on a loaded machine). Here the output spec is parsed once and the caller passes the
    flat inputs (the parameters, then the arguments that are not None: the order
    ``torch.utils._pytree`` flattens them in, checked against it when the package is loaded).
    """

    def __init__(self, package: str, example: tuple):
        self.model = torch._inductor.aoti_load_package(package)
        _, out_spec = self.model.loader.get_call_spec()
        self.out_spec = pytree.treespec_loads(out_spec)
        expected = [x for x in pytree.tree_flatten((example, {}))[0]
                    if isinstance(x, torch.Tensor)]  # what AOTICompiledModel would pass
        if [id(x) for x in expected] != [id(x) for x in self.flat(*example)]:
            raise RuntimeError("unexpected input layout of the compiled package")

    @staticmethod
    def flat(tensors: tuple, *args: Any) -> list[torch.Tensor]:
        return [*tensors, *(a for a in args if a is not None)]

    def __call__(self, tensors: tuple, *args: Any) -> Any:
        outputs = self.model.loader.boxed_run(self.flat(tensors, *args))
        return pytree.tree_unflatten(outputs, self.out_spec)


class AOTStep:
    """``fn(*tensors)`` of ``owner`` (a bound method), compiled ahead of time per input signature.

    The first call with a new signature (every argument's shape, strides and dtype, or None)
    exports and compiles it (tens of seconds); later calls run the compiled library. If export
    or compilation fails (a data-dependent branch, no C++ compiler), a warning says why and
    that signature runs ``fallback`` (default: ``fn`` itself).

    Args:
        owner: the module whose parameters and buffers ``fn`` reads.
        fn: the step, taking tensors (or None) and returning a pytree of tensors.
        fallback: what to run for a signature that could not be compiled.
    """

    def __init__(self, owner: nn.Module, fn: Callable[..., Any],
                 fallback: Callable[..., Any] | None = None):
        self.fn, self.fallback = fn, fallback or fn
        self._bound = _Bound(owner, fn)
        # (the parameter or buffer dict of the module that owns it, the name in that dict):
        # looked up on every call, so a replaced parameter is picked up too
        self._slots: list[tuple[dict, str]] = []
        names = []
        for prefix, module in self._bound.named_modules():
            for table in (module._parameters, module._buffers):
                for name, tensor in table.items():
                    if tensor is not None:
                        self._slots.append((table, name))
                        names.append(f"{prefix}.{name}" if prefix else name)
        self._exportable = _Functional(self._bound, names)
        self._compiled: dict[tuple, tuple[Callable[..., Any], bool]] = {}
        self._workdir = tempfile.TemporaryDirectory(prefix="netmarl-aot-")

    @staticmethod
    def signature(args: tuple) -> tuple:
        """What a compiled library is specialised to: each argument's shape, strides, dtype."""
        return tuple(None if a is None else (tuple(a.shape), a.stride(), a.dtype) for a in args)

    def __call__(self, *args: Any) -> Any:
        if torch.is_grad_enabled():
            raise RuntimeError("AOTStep runs without autograd; call it under torch.no_grad()")
        key = self.signature(args)
        entry = self._compiled.get(key)
        if entry is None:
            entry = self._compiled[key] = self._build(args)
        run, takes_tensors = entry
        if takes_tensors:
            return run(tuple(table[name] for table, name in self._slots), *args)
        return run(*args)

    def _build(self, args: tuple) -> tuple[Callable[..., Any], bool]:
        """Export the step for ``args``' signature and compile it; or the fallback."""
        tensors = tuple(table[name].detach() for table, name in self._slots)
        path = Path(self._workdir.name) / f"step{len(self._compiled)}.pt2"
        try:
            with warnings.catch_warnings():  # torch's own deprecation notices while exporting
                warnings.simplefilter("ignore", FutureWarning)
                warnings.simplefilter("ignore", DeprecationWarning)
                program = torch.export.export(self._exportable, (tensors, *args), strict=False)
                package = torch._inductor.aoti_compile_and_package(program,
                                                                   package_path=str(path))
                return _Library(package, (tensors, *args)), True
        except Exception as err:  # noqa: BLE001 - any failure means: run the fallback
            first_line = (str(err).splitlines() or [""])[0][:200]
            warnings.warn(f"AOT compilation of {getattr(self.fn, '__name__', 'the step')} failed "
                          f"({type(err).__name__}: {first_line}); running its fallback",
                          RuntimeWarning, stacklevel=3)
            return self.fallback, False
