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
  :func:`stencil_overflow` (the solver carries the flag and refuses to go on).
* ``"scatter"``: ``.at[].add`` scatter / gather with computed indices. Works
  for any displacement; XLA's scatter is serial on CPU and atomic on GPU.

On periodic axes indices wrap; on unbounded axes whatever leaves the box is
dropped (free space, zero outside).
"""

from __future__ import annotations

import dataclasses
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


def _shift_field(grid, f, n0, sign):
    """Shift ``f`` by the integer vector ``sign * n0`` (wrap on periodic axes, zero fill otherwise)."""
    lead = f.ndim - grid.ndim
    for a in range(grid.ndim):
        ax = lead + a
        k = sign * n0[a]
        f = jnp.roll(f, k, axis=ax)
        if not grid.periodic[a]:
            idx = jnp.arange(grid.shape[a])
            src = idx - k
            valid = (src >= 0) & (src < grid.shape[a])
            f = jnp.where(valid.reshape((-1,) + (1,) * (grid.ndim - a - 1)), f, 0)
    return f


def _pad_axis(x, axis, before, after):
    pad = [(0, 0)] * x.ndim
    pad[axis] = (before, after)
    return jnp.pad(x, pad)


def _fold_halo(grid, out, lead, halo):
    """Remove the halo of width ``halo`` on every axis, wrapping it back on periodic axes."""
    for a in range(grid.ndim):
        ax = lead + a
        n = grid.shape[a]
        core = jax.lax.slice_in_dim(out, halo, halo + n, axis=ax)
        if grid.periodic[a] and halo > 0:
            left = jax.lax.slice_in_dim(out, 0, halo, axis=ax)
            right = jax.lax.slice_in_dim(out, halo + n, 2 * halo + n, axis=ax)
            zeros = jnp.zeros_like(jax.lax.slice_in_dim(core, 0, n - halo, axis=ax))
            core = core + jnp.concatenate([right, zeros], axis=ax) + jnp.concatenate([zeros, left], axis=ax)
        out = core
    return out


# ----------------------------------------------------------------- stencil form
# Every output node receives from the particles born within ``reach`` cells of
# it. The offsets of all axes but the last run in a ``fori_loop`` (so the
# program stays small whatever the reach); the last axis' offsets are unrolled.
def _offset_weights(grid, kernel, s, reach):
    """Per axis, ``W(s_a - o)`` for ``o = -reach .. reach`` stacked on a new leading axis."""
    offs = jnp.arange(-reach, reach + 1, dtype=s.dtype).reshape((-1,) + (1,) * grid.ndim)
    return [kernel(s[a][None] - offs) for a in range(grid.ndim)]


def _outer_index(k, width, n_outer):
    """Unravel the loop counter ``k`` into per-axis offset indices (0 .. width-1)."""
    idx = []
    for _ in range(n_outer):
        idx.append(k % width)
        k = k // width
    return idx[::-1]


def _residual(grid, disp, dtype):
    s = _cells(grid, disp).astype(dtype)
    n0 = _bulk_shift(s)
    return s - n0.reshape((-1,) + (1,) * grid.ndim).astype(s.dtype), n0


def _stencil_remesh(grid: Grid, kernel: Kernel, max_shift: int):
    reach = kernel.half_support - 1 + max_shift
    width = 2 * reach + 1
    nd = grid.ndim
    n_last = grid.shape[-1]

    def remesh(q, disp):
        lead = q.ndim - nd
        s, n0 = _residual(grid, disp, q.dtype)
        w = _offset_weights(grid, kernel, s, reach)
        w_last = [w[-1][j] for j in range(width)]
        acc = jnp.zeros(q.shape[:lead] + tuple(n + 2 * reach for n in grid.shape), q.dtype)

        def body(k, acc):
            ks = _outer_index(k, width, nd - 1)
            qw = q
            for a, ka in enumerate(ks):
                qw = qw * jax.lax.dynamic_index_in_dim(w[a], ka, 0, keepdims=False)
            # the last axis: unrolled shifts of the row block
            block = 0
            for j in range(width):
                block = block + _pad_axis(qw * w_last[j], q.ndim - 1, j, width - 1 - j)
            start = (0,) * lead + tuple(ks) + (0,)
            size = q.shape[: q.ndim - 1] + (n_last + 2 * reach,)
            cur = jax.lax.dynamic_slice(acc, start, size)
            return jax.lax.dynamic_update_slice(acc, cur + block, start)

        acc = jax.lax.fori_loop(0, width ** (nd - 1), body, acc)
        out = _fold_halo(grid, acc, lead, reach)
        return _shift_field(grid, out, n0, +1)

    return remesh


def _stencil_interp(grid: Grid, kernel: Kernel, max_shift: int):
    reach = kernel.half_support - 1 + max_shift
    width = 2 * reach + 1
    nd = grid.ndim
    n_last = grid.shape[-1]

    def interpolate(f, disp):
        lead = f.ndim - nd
        s, n0 = _residual(grid, disp, f.dtype)
        w = _offset_weights(grid, kernel, s, reach)
        f = _shift_field(grid, f, n0, -1)
        for a in range(nd):
            mode = "wrap" if grid.periodic[a] else "constant"
            f = jnp.pad(f, [(0, 0)] * (lead + a) + [(reach, reach)] + [(0, 0)] * (nd - a - 1), mode=mode)

        def body(k, total):
            ks = _outer_index(k, width, nd - 1)
            start = (0,) * lead + tuple(ks) + (0,)
            size = f.shape[:lead] + grid.shape[:-1] + (n_last + 2 * reach,)
            rows = jax.lax.dynamic_slice(f, start, size)
            wk = 1.0
            for a, ka in enumerate(ks):
                wk = wk * jax.lax.dynamic_index_in_dim(w[a], ka, 0, keepdims=False)
            part = 0
            for j in range(width):
                part = part + w[-1][j] * jax.lax.slice_in_dim(rows, j, j + n_last, axis=f.ndim - 1)
            return total + wk * part

        zero = jnp.zeros(f.shape[:lead] + grid.shape, f.dtype)
        return jax.lax.fori_loop(0, width ** (nd - 1), body, zero)

    return interpolate


# ----------------------------------------------------------------- scatter form
def _scatter_indices(grid: Grid, kernel: Kernel, disp, dtype):
    """Per axis: a list over kernel taps of (index, valid, weight) arrays."""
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
            w = kernel(frac[a] - j)
            if grid.periodic[a]:
                entries.append((jnp.mod(idx, n), None, w))
            else:
                valid = (idx >= 0) & (idx < n)
                entries.append((jnp.where(valid, idx, n), valid, w))
        per_axis.append(entries)
    return per_axis


def _combinations(per_axis):
    combos = [((), None, 1.0)]
    for entries in per_axis:
        new = []
        for idx_t, valid_t, w_t in combos:
            for idx, valid, w in entries:
                v = valid if valid_t is None else (valid_t if valid is None else valid_t & valid)
                new.append((idx_t + (idx,), v, w_t * w))
        combos = new
    return combos


def _scatter_remesh(grid: Grid, kernel: Kernel):
    def remesh(q, disp):
        out = jnp.zeros_like(q)
        for idx, _valid, w in _combinations(_scatter_indices(grid, kernel, disp, q.dtype)):
            out = out.at[(Ellipsis,) + idx].add(q * w, mode="drop")
        return out

    return remesh


def _gather_interp(grid: Grid, kernel: Kernel):
    def interpolate(f, disp):
        total = jnp.zeros_like(f)
        for idx, valid, w in _combinations(_scatter_indices(grid, kernel, disp, f.dtype)):
            vals = f.at[(Ellipsis,) + idx].get(mode="fill", fill_value=0)
            total = total + w * vals
        return total

    return interpolate
