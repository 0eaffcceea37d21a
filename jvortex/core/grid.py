"""Uniform Cartesian grids in any dimension.

A :class:`Grid` is a frozen, hashable description of where the nodes are and
what happens at the edge of the box on each axis. It is never traced: it fixes
array shapes and code paths, so it is passed to builders (``make_*``) and
closed over, exactly like ``jax_cfd.base.grids.Grid``.

Nodes sit at ``x_i = lower + i * h`` for ``i = 0 .. n - 1`` with
``h = (upper - lower) / n`` on every axis. On a ``periodic`` axis node ``n``
is node ``0``; on an ``unbounded`` axis the field is taken to be zero outside
``[lower, upper)`` (free space).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

BOUNDARIES = ("periodic", "unbounded")

__all__ = ["Grid", "BOUNDARIES", "node_coordinates", "axis_coordinate"]


@dataclasses.dataclass(frozen=True)
class Grid:
    """A uniform N-D grid with a boundary kind per axis.

    Args:
      shape: number of nodes per axis.
      lower: lower corner of the box per axis.
      upper: upper corner of the box per axis (exclusive on periodic axes).
      boundary: ``"periodic"`` or ``"unbounded"`` per axis, or one name for all.

    Example:
      >>> g = Grid((64, 64), (0, 0), (2 * math.pi, 2 * math.pi), "periodic")
      >>> g.ndim, g.spacing[0] == g.spacing[1]
      (2, True)
    """

    shape: tuple[int, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    boundary: tuple[str, ...]

    def __init__(
        self,
        shape: Sequence[int],
        lower: Sequence[float] | float = 0.0,
        upper: Sequence[float] | float = 2 * math.pi,
        boundary: Sequence[str] | str = "periodic",
    ):
        shape = tuple(int(s) for s in _as_tuple(shape, None, "shape"))
        ndim = len(shape)
        if ndim not in (2, 3):
            raise ValueError(f"shape={shape!r}: a grid has 2 or 3 axes")
        if any(s < 4 for s in shape):
            raise ValueError(f"shape={shape!r}: every axis needs at least 4 nodes")
        lower = tuple(float(v) for v in _as_tuple(lower, ndim, "lower"))
        upper = tuple(float(v) for v in _as_tuple(upper, ndim, "upper"))
        if isinstance(boundary, str):
            boundary = (boundary,) * ndim
        boundary = tuple(boundary)
        if len(boundary) != ndim:
            raise ValueError(f"boundary={boundary!r}: needs one entry per axis ({ndim})")
        for b in boundary:
            if b not in BOUNDARIES:
                raise ValueError(f"boundary={b!r}: allowed values are {BOUNDARIES}")
        for lo, up in zip(lower, upper):
            if not (math.isfinite(lo) and math.isfinite(up) and up > lo):
                raise ValueError(f"lower={lower!r}, upper={upper!r}: need finite upper > lower")
        spacing = [(u - lo) / n for lo, u, n in zip(lower, upper, shape)]
        if max(spacing) / min(spacing) - 1 > 1e-9:
            raise ValueError(
                f"spacing={tuple(spacing)!r}: jvortex needs the same spacing on every axis "
                "(isotropic kernels and Green's functions); adjust shape or bounds"
            )
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)
        object.__setattr__(self, "boundary", boundary)

    # ------------------------------------------------------------------ derived
    @property
    def ndim(self) -> int:
        return len(self.shape)

    @property
    def spacing(self) -> tuple[float, ...]:
        return tuple((u - lo) / n for lo, u, n in zip(self.lower, self.upper, self.shape))

    @property
    def h(self) -> float:
        """The (isotropic) grid spacing."""
        return self.spacing[0]

    @property
    def cell_volume(self) -> float:
        return float(np.prod(self.spacing))

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def periodic(self) -> tuple[bool, ...]:
        return tuple(b == "periodic" for b in self.boundary)

    @property
    def all_periodic(self) -> bool:
        return all(self.periodic)

    @property
    def all_unbounded(self) -> bool:
        return not any(self.periodic)

    @property
    def length(self) -> tuple[float, ...]:
        return tuple(u - lo for lo, u in zip(self.lower, self.upper))

    def axes(self) -> tuple[np.ndarray, ...]:
        """1-D node coordinates per axis (numpy, float64)."""
        return tuple(lo + h * np.arange(n) for lo, h, n in zip(self.lower, self.spacing, self.shape))

    def mesh(self) -> tuple[np.ndarray, ...]:
        """Node coordinates as ``ndim`` arrays of ``shape`` (numpy, float64, ``ij`` indexing)."""
        return tuple(np.meshgrid(*self.axes(), indexing="ij"))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _as_tuple(value, ndim, name):
    if np.ndim(value) == 0:
        if ndim is None:
            raise ValueError(f"{name}={value!r}: expected a sequence")
        return (value,) * ndim
    value = tuple(value)
    if ndim is not None and len(value) != ndim:
        raise ValueError(f"{name}={value!r}: expected {ndim} entries")
    return value


def axis_coordinate(grid: Grid, axis: int, dtype, ndim_out: int | None = None):
    """The node coordinate along ``axis``, generated in the traced program (``lax.broadcasted_iota``),
    broadcastable to ``grid.shape`` (length 1 on the other axes; ``ndim_out`` leading-pads with unit axes).

    In a jitted step this is an iota fused into its consumer, not a constant baked into the program.
    """
    shape = [1] * grid.ndim
    shape[axis] = grid.shape[axis]
    i = jax.lax.broadcasted_iota(dtype, tuple(shape), axis)
    x = jnp.asarray(grid.lower[axis], dtype) + jnp.asarray(grid.spacing[axis], dtype) * i
    if ndim_out is not None:
        x = x.reshape((1,) * (ndim_out - grid.ndim) + x.shape)
    return x


def node_coordinates(grid: Grid, dtype):
    """Node coordinates ``(*grid.shape, ndim)`` (``ij`` order) generated in the traced program from iota:
    the in-graph twin of :meth:`Grid.mesh`, for use inside jitted code (no large constants)."""
    return jnp.stack([jnp.broadcast_to(axis_coordinate(grid, a, dtype), grid.shape) for a in range(grid.ndim)],
                     axis=-1)
