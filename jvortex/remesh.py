r"""Particles <-> grid: interpolation and remeshing.

Particles are born on the grid nodes every step and carried by a displacement
``disp`` (physical units, shape ``(ndim, *grid.shape)``): the particle born at
node :math:`x_i` sits at :math:`x_i + d_i`. With a kernel :math:`W` (in grid
units, tensor product over axes) the two operations are

.. math::
   \text{interpolate:}\quad f_p = \sum_j f_j \prod_a W\!\Big(\frac{x_{p,a} - x_{j,a}}{h}\Big),
   \qquad
   \text{remesh:}\quad q_j = \sum_p q_p \prod_a W\!\Big(\frac{x_{p,a} - x_{j,a}}{h}\Big),

one the transpose of the other. Strengths are stored per node as field
values (equal volumes), so remeshing conserves :math:`\sum_j q_j` exactly and
the moments up to the kernel's order.

Two implementations, identical in exact arithmetic:

* ``"stencil"`` (default): scatter-free. A particle moves at most
  ``max_shift`` cells from its node (after removing a common integer shift, the
  rounded mean displacement), so every output node is a sum of a fixed set of
  shifted elementwise products. Cheap on CPU and GPU, and its gradient is
  again a sum of shifts. Displacements beyond ``max_shift`` are flagged by
  :func:`stencil_overflow`: the step ORs it into ``State.overflow`` and the
  host driver (:mod:`jvortex.runner`) stops the run when it is set.
* ``"scatter"``: ``.at[].add`` scatter / gather with computed indices. Works
  for any displacement; XLA's scatter is serial on CPU and atomic on GPU.

On periodic axes indices wrap; on unbounded axes whatever leaves the box is
dropped (free space, zero outside).
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Callable

import jax
import jax.numpy as jnp

from .grid import Grid
from .kernels import Kernel, get_kernel

METHODS = ("stencil", "scatter")

__all__ = ["Remesher", "make_remesher", "METHODS", "stencil_overflow"]


@dataclasses.dataclass(frozen=True)
class Remesher:
    """The pair of pure closures built by :func:`make_remesher`.

    ``remesh(q, disp)`` and ``interpolate(f, disp)`` take fields with any
    leading component axes, ``(..., *grid.shape)``, and a displacement of shape
    ``(ndim, *grid.shape)``.
    """

    remesh: Callable
    interpolate: Callable
    kernel: Kernel
    method: str
    max_shift: int


def make_remesher(grid: Grid, kernel: str | Kernel = "m4p", method: str = "stencil", max_shift: int = 2) -> Remesher:
    """Build remeshing and interpolation closures for ``grid``.

    Args:
      grid: the grid.
      kernel: kernel name or :class:`~jvortex.kernels.Kernel`.
      method: ``"stencil"`` or ``"scatter"``.
      max_shift: stencil form only, the largest displacement (in cells, per
        axis, after removing the common integer shift) that is represented.
    """
    kernel = get_kernel(kernel)
    if method not in METHODS:
        raise ValueError(f"method={method!r}: allowed values are {METHODS}")
    max_shift = int(max_shift)
    if max_shift < 0:
        raise ValueError(f"max_shift={max_shift!r}: must be >= 0")
    reach = kernel.half_support - 1 + (max_shift if method == "stencil" else 0)
    for n in grid.shape:
        if n < 2 * reach + 2 or n < kernel.support:
            raise ValueError(
                f"grid.shape={grid.shape!r}: too small for kernel {kernel.name!r} "
                f"(support {kernel.support}) with max_shift={max_shift}; need at least "
                f"{max(2 * reach + 2, kernel.support)} nodes per axis"
            )
    if method == "stencil":
        remesh = _stencil_remesh(grid, kernel, max_shift)
        interp = _stencil_interp(grid, kernel, max_shift)
    else:
        remesh = _scatter_remesh(grid, kernel)
        interp = _gather_interp(grid, kernel)
    return Remesher(remesh, interp, kernel, method, max_shift)


# ----------------------------------------------------------------- helpers
def _cells(grid, disp):
    return disp / jnp.asarray(grid.h, disp.dtype)


def _bulk_shift(s):
    """Common integer shift per axis: the rounded mean displacement (no gradient)."""
    axes = tuple(range(1, s.ndim))
    return jax.lax.stop_gradient(jnp.round(jnp.mean(s, axis=axes))).astype(jnp.int32)


def stencil_overflow(grid: Grid, disp, max_shift: int):
    """True where the stencil form cannot represent ``disp`` (beyond ``max_shift`` cells)."""
    s = _cells(grid, disp)
    n0 = _bulk_shift(s)
    excursion = jnp.abs(s - n0.reshape((-1,) + (1,) * grid.ndim).astype(s.dtype))
    return jnp.max(excursion) > max_shift


def _shift_pad(grid, x, lead, n0, sign, reach):
    """Pad ``x`` by ``reach`` on every grid axis; on unbounded axes also shift it by ``sign * n0``.

    Unbounded axes are zero-padded first and then shifted with zero fill, so
    values within ``reach`` of the box on the shifted side are kept (what leaves
    the padded box is outside the box). Periodic axes are only wrap-padded:
    their shift is one roll of the (smaller) result, see :func:`_roll_periodic`.
    """
    for a in range(grid.ndim):
        ax = lead + a
        pad = [(0, 0)] * x.ndim
        pad[ax] = (reach, reach)
        if grid.periodic[a]:
            x = jnp.pad(x, pad, mode="wrap")
        else:
            k = sign * n0[a]
            x = jnp.roll(jnp.pad(x, pad), k, axis=ax)
            m = x.shape[ax]
            src = jnp.arange(m) - k
            valid = (src >= 0) & (src < m)
            x = jnp.where(valid.reshape((-1,) + (1,) * (x.ndim - ax - 1)), x, 0)
    return x


def _roll_periodic(grid, x, n0, sign):
    """Roll ``x`` by ``sign * n0`` along the periodic grid axes."""
    lead = x.ndim - grid.ndim
    for a in range(grid.ndim):
        if grid.periodic[a]:
            x = jnp.roll(x, sign * n0[a], axis=lead + a)
    return x


# ----------------------------------------------------------------- stencil form
# Gather form: node i collects from the particles born at i - o for every offset
# o in [-reach, reach]^d, with the particles' kernel weights W(s - o) computed
# once. Each term is an elementwise product of shifted views, so XLA fuses them
# into a few passes over memory.


def _offset_weights(grid, kernel, s, reach):
    """Per axis, ``W(s_a - o)`` for ``o = -reach .. reach`` stacked on a new leading axis."""
    offs = jnp.arange(-reach, reach + 1, dtype=s.dtype).reshape((-1,) + (1,) * grid.ndim)
    return [kernel(s[a][None] - offs) for a in range(grid.ndim)]


def _residual(grid, disp, dtype):
    s = _cells(grid, disp).astype(dtype)
    n0 = _bulk_shift(s)
    return s - n0.reshape((-1,) + (1,) * grid.ndim).astype(s.dtype), n0


def _sum_offsets(grid, width, term, zero):
    """``sum over ks in [0, width)^ndim of term(ks)``.

    The last axis' offsets are unrolled (static slices that XLA fuses); the
    others run in a ``fori_loop`` (measured 2-4x faster than unrolling them,
    and the program stays small whatever the reach).
    """
    n_loop = grid.ndim - 1

    def body(k, total):
        outer, kk = [], k
        for _ in range(n_loop):
            outer.append(kk % width)
            kk = kk // width
        outer = outer[::-1]
        for j in range(width):
            total = total + term(tuple(outer) + (j,))
        return total

    return jax.lax.fori_loop(0, width**n_loop, body, zero)


def _take(x, start, size):
    """Slice ``x`` (static when ``start`` is static, else ``dynamic_slice``)."""
    if all(isinstance(s_, int) for s_ in start):
        return jax.lax.slice(x, start, tuple(a + b for a, b in zip(start, size)))
    return jax.lax.dynamic_slice(x, start, size)


def _stencil_remesh(grid: Grid, kernel: Kernel, max_shift: int):
    reach = kernel.half_support - 1 + max_shift
    width = 2 * reach + 1
    nd = grid.ndim

    def remesh(q, disp):
        lead = q.ndim - nd
        s, n0 = _residual(grid, disp, q.dtype)
        # move the particles' birth nodes by the common shift, then gather with the residual
        w = [_shift_pad(grid, wa, 1, n0, +1, reach) for wa in _offset_weights(grid, kernel, s, reach)]
        qp = _shift_pad(grid, q, lead, n0, +1, reach)

        def term(ks):
            # the particle born at i - o sits at padded index i + (reach - o) = i + (width - 1 - k)
            start = tuple(width - 1 - k for k in ks)
            val = _take(qp, (0,) * lead + start, q.shape)
            for a, k in enumerate(ks):
                val = val * _take(w[a], (k,) + start, (1,) + grid.shape)[0]
            return val

        return _roll_periodic(grid, _sum_offsets(grid, width, term, jnp.zeros_like(q)), n0, +1)

    return remesh


def _stencil_interp(grid: Grid, kernel: Kernel, max_shift: int):
    reach = kernel.half_support - 1 + max_shift
    width = 2 * reach + 1
    nd = grid.ndim

    def interpolate(f, disp):
        lead = f.ndim - nd
        s, n0 = _residual(grid, disp, f.dtype)
        w = _offset_weights(grid, kernel, s, reach)
        fp = _shift_pad(grid, _roll_periodic(grid, f, n0, -1), lead, n0, -1, reach)
        out_shape = f.shape[:lead] + grid.shape

        def term(ks):
            # node i + o of the particle born at i, o = k - reach: padded index i + k
            val = _take(fp, (0,) * lead + tuple(ks), out_shape)
            for a, k in enumerate(ks):
                wk = w[a][k] if isinstance(k, int) else jax.lax.dynamic_index_in_dim(w[a], k, 0, keepdims=False)
                val = val * wk
            return val

        return _sum_offsets(grid, width, term, jnp.zeros(out_shape, f.dtype))

    return interpolate


# ----------------------------------------------------------------- scatter form
def _scatter_indices(grid: Grid, kernel: Kernel, disp, dtype):
    """Per axis, a list over kernel taps of ``(index, weight)`` arrays.

    Indices that leave an unbounded axis are set to ``n`` (out of range), so
    ``mode="drop"`` / ``mode="fill"`` discards them.
    """
    s = _cells(grid, disp).astype(dtype)
    base = jnp.floor(s)
    frac = s - base
    base = base.astype(jnp.int32)
    node = jnp.indices(grid.shape, dtype=jnp.int32)
    taps = range(-kernel.half_support + 1, kernel.half_support + 1)
    per_axis = []
    for a in range(grid.ndim):
        n = grid.shape[a]
        entries = []
        for j in taps:
            idx = node[a] + base[a] + j
            idx = jnp.mod(idx, n) if grid.periodic[a] else jnp.where((idx >= 0) & (idx < n), idx, n)
            entries.append((idx, kernel(frac[a] - j)))
        per_axis.append(entries)
    return per_axis


def _combinations(per_axis):
    """Tensor product of the per-axis taps: a list of ``(index tuple, weight)``."""
    combos = [((), 1.0)]
    for entries in per_axis:
        combos = [(idx_t + (idx,), w_t * w) for idx_t, w_t in combos for idx, w in entries]
    return combos


def _scatter_remesh(grid: Grid, kernel: Kernel):
    def remesh(q, disp):
        lead = q.shape[: q.ndim - grid.ndim]
        combos = _combinations(_scatter_indices(grid, kernel, disp, q.dtype))
        # one scatter over all taps: (taps, ...) indices and values
        idx = tuple(jnp.stack([c[0][a] for c in combos]) for a in range(grid.ndim))
        vals = jnp.stack([q * c[1] for c in combos], axis=len(lead))
        out = jnp.zeros_like(q)
        return out.at[(Ellipsis,) + idx].add(vals, mode="drop")

    return remesh


def _gather_interp(grid: Grid, kernel: Kernel):
    def interpolate(f, disp):
        total = jnp.zeros_like(f)
        for idx, w in _combinations(_scatter_indices(grid, kernel, disp, f.dtype)):
            vals = f.at[(Ellipsis,) + idx].get(mode="fill", fill_value=0)
            total = total + w * vals
        return total

    return interpolate
