"""Array namespaces: the link physics is written once against `xp`, run on numpy or torch.

Only what the rate formula needs, spelled the same for both. The numpy namespace binds numpy's
own functions (no wrapper on the hot ones), so the numpy results are the very same operations as
before; the torch one maps each name to its torch twin. torch is imported only when a tensor
arrives (`namespace_of`) or `torch_namespace()` is asked for.

array-api-compat would give the same for more libraries; two backends do not need a dependency.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np


class NumpyNamespace:
    """numpy behind the names the formulas use (numpy's own functions where the call matches:
    `sum(x, axis=…)`, `concat(arrays, axis=…)`, …, so the numpy path adds no Python layer)."""

    name = "numpy"
    inf: float = np.inf
    sqrt: Any = staticmethod(np.sqrt)
    exp: Any = staticmethod(np.exp)
    log10: Any = staticmethod(np.log10)
    log2: Any = staticmethod(np.log2)
    atan2: Any = staticmethod(np.arctan2)
    rad2deg: Any = staticmethod(np.degrees)
    where: Any = staticmethod(np.where)
    minimum: Any = staticmethod(np.minimum)
    maximum: Any = staticmethod(np.maximum)
    isfinite: Any = staticmethod(np.isfinite)
    power: Any = staticmethod(np.power)
    concat: Any = staticmethod(np.concatenate)
    broadcast_to: Any = staticmethod(np.broadcast_to)
    take_along_axis: Any = staticmethod(np.take_along_axis)
    argmin: Any = staticmethod(np.argmin)
    min: Any = staticmethod(np.min)
    sum: Any = staticmethod(np.sum)

    @staticmethod
    def asarray(x: Any, dtype: Any = None, device: Any = None) -> np.ndarray:
        return np.asarray(x, dtype=np.float64 if dtype is None else dtype)

    @staticmethod
    def asarray_like(x: Any, ref: Any) -> np.ndarray:
        return np.asarray(x, dtype=np.float64)

    @staticmethod
    def full_like(x: Any, value: float) -> Any:
        return np.full(np.shape(x), value)

    @staticmethod
    def to_int64(x: Any) -> Any:
        return x.astype(np.int64)

    @staticmethod
    def copy(x: Any) -> Any:
        return np.array(x, copy=True)

    # updates of an array the caller owns: in place on numpy (no allocation), returned
    @staticmethod
    def where_into(dst: Any, cond: Any, src: Any) -> Any:
        np.copyto(dst, src, where=cond)
        return dst

    @staticmethod
    def minimum_into(dst: Any, other: Any) -> Any:
        return np.minimum(dst, other, out=dst)

    @staticmethod
    def maximum_into(dst: Any, other: Any) -> Any:
        return np.maximum(dst, other, out=dst)

    @staticmethod
    def add_into(dst: Any, other: Any) -> Any:
        dst += other
        return dst

    @staticmethod
    def divide_into(dst: Any, other: Any) -> Any:
        return np.divide(dst, other, out=dst)

    @staticmethod
    def log1p_into(dst: Any) -> Any:
        return np.log1p(dst, out=dst)

    @staticmethod
    def zeros_like_rows(ref: Any, n_rows: int) -> Any:
        """(n_rows, ref.shape[1]) zeros of ref's kind."""
        return np.zeros((n_rows, ref.shape[1]))

    @staticmethod
    def to_numpy(x: Any) -> np.ndarray:
        return np.asarray(x)


class TorchNamespace:
    """torch behind the same names; arrays keep their device and dtype."""

    name = "torch"

    def __init__(self) -> None:
        import torch

        self.torch = torch
        self.inf = float("inf")
        self.sqrt: Any = torch.sqrt
        self.exp: Any = torch.exp
        self.log10: Any = torch.log10
        self.log2: Any = torch.log2
        self.atan2: Any = torch.atan2
        self.rad2deg: Any = torch.rad2deg
        self.isfinite: Any = torch.isfinite
        self.power: Any = torch.pow

    def asarray(self, x: Any, dtype: Any = None, device: Any = None) -> Any:
        torch = self.torch
        if isinstance(x, torch.Tensor):
            if dtype is None and device is None:
                return x
            return x.to(dtype=dtype or x.dtype, device=device or x.device)
        return torch.as_tensor(np.asarray(x, dtype=np.float64), dtype=dtype or torch.float64,
                               device=device)  # fmt: skip

    def asarray_like(self, x: Any, ref: Any) -> Any:
        """`x` as a tensor on `ref`'s device with `ref`'s dtype (a scalar height, say)."""
        return self.torch.as_tensor(x, dtype=ref.dtype, device=ref.device)

    def where(self, cond: Any, a: Any, b: Any) -> Any:
        return self.torch.where(cond, a, b)

    def minimum(self, a: Any, b: Any) -> Any:
        return self.torch.minimum(a, self._like(b, a))

    def maximum(self, a: Any, b: Any) -> Any:
        if not isinstance(b, self.torch.Tensor):
            return self.torch.clamp(a, min=b)
        return self.torch.maximum(a, b)

    def sum(self, x: Any, axis: int) -> Any:
        return self.torch.sum(x, dim=axis)

    def min(self, x: Any, axis: int) -> Any:
        return self.torch.amin(x, dim=axis)

    def argmin(self, x: Any, axis: int) -> Any:
        # torch.argmin returns the first minimal index, as numpy does (ties to the GBS)
        return self.torch.argmin(x, dim=axis)

    def take_along_axis(self, x: Any, idx: Any, axis: int) -> Any:
        return self.torch.take_along_dim(x, idx, dim=axis)

    def concat(self, arrays: list[Any], axis: int) -> Any:
        return self.torch.cat(arrays, dim=axis)

    def broadcast_to(self, x: Any, shape: tuple[int, ...]) -> Any:
        return x.expand(*shape)

    def full_like(self, x: Any, value: float) -> Any:
        return self.torch.full_like(x, value)

    def to_int64(self, x: Any) -> Any:
        return x.to(self.torch.int64)

    def copy(self, x: Any) -> Any:
        return x.clone()

    # the numpy namespace updates in place; torch returns new tensors (autograd- and GPU-safe)
    def where_into(self, dst: Any, cond: Any, src: Any) -> Any:
        return self.torch.where(cond, src, dst)

    def minimum_into(self, dst: Any, other: Any) -> Any:
        return self.torch.minimum(dst, other)

    def maximum_into(self, dst: Any, other: Any) -> Any:
        return self.maximum(dst, other)

    def add_into(self, dst: Any, other: Any) -> Any:
        return dst + other

    def divide_into(self, dst: Any, other: Any) -> Any:
        return dst / other

    def log1p_into(self, dst: Any) -> Any:
        return self.torch.log1p(dst)

    def zeros_like_rows(self, ref: Any, n_rows: int) -> Any:
        return self.torch.zeros((n_rows, ref.shape[1]), dtype=ref.dtype, device=ref.device)

    def to_numpy(self, x: Any) -> np.ndarray:
        return x.detach().cpu().numpy()

    def _like(self, value: Any, ref: Any) -> Any:
        if isinstance(value, self.torch.Tensor):
            return value
        return self.torch.full_like(ref, value)


NUMPY = NumpyNamespace()


@cache
def torch_namespace() -> TorchNamespace:
    return TorchNamespace()


def namespace_of(*arrays: Any) -> NumpyNamespace | TorchNamespace:
    """torch if any argument is a torch tensor (without importing torch otherwise), else numpy."""
    for a in arrays:
        if type(a).__module__.startswith("torch"):
            return torch_namespace()
    return NUMPY
