"""The solid's restartable state."""

from __future__ import annotations

from dataclasses import dataclass, replace
from os import PathLike

import numpy as np

__all__ = ["SolidState"]


@dataclass(frozen=True, eq=False)
class SolidState:
    """Nodal displacement ``u`` (N, 3) m, velocity ``v`` m/s, acceleration ``a`` m/s^2 and time ``t`` s."""

    u: np.ndarray
    v: np.ndarray
    a: np.ndarray
    t: float = 0.0

    def __post_init__(self) -> None:
        for name in ("u", "v", "a"):
            arr = np.array(getattr(self, name), dtype=np.float64).reshape(-1, 3)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if not (self.u.shape == self.v.shape == self.a.shape):
            raise ValueError("u, v and a must have the same shape (N, 3)")

    @classmethod
    def zeros(cls, n_nodes: int, t: float = 0.0) -> SolidState:
        """Undeformed state at rest."""
        z = np.zeros((n_nodes, 3))
        return cls(z, z, z, t)

    def replace(self, **changes) -> SolidState:
        """Copy with fields changed."""
        return replace(self, **changes)

    def save(self, path: str | PathLike) -> None:
        """Write an ``.npz`` restart file."""
        np.savez(path, u=self.u, v=self.v, a=self.a, t=np.float64(self.t))

    @classmethod
    def load(cls, path: str | PathLike) -> SolidState:
        """Read a restart file written by :meth:`save`."""
        with np.load(path) as d:
            return cls(d["u"], d["v"], d["a"], float(d["t"]))
