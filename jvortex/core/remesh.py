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
  shifted elementwise products. Cheap on CPU and GPU. Its derivatives are
  custom JVP rules (see *Derivatives* below) that are again sums of shifted
  products, with the kernel derivative of :meth:`~jvortex.core.kernels.Kernel.derivative`;
  reverse mode is JAX's transpose of them and costs a few forward passes
  (``jvp``, ``grad`` and their nesting all work, as do ``vmap`` and ``jit``).
  Displacements beyond ``max_shift`` are flagged by
  :func:`stencil_overflow`: the step ORs it into ``State.overflow`` and the
  host driver (:mod:`jvortex.app.runner`) stops the run when it is set.
* ``"scatter"``: ``.at[].add`` scatter / gather with computed indices. Works
  for any displacement; XLA's scatter is serial on CPU and atomic on GPU.

On periodic axes indices wrap; on unbounded axes whatever leaves the box is
dropped (free space, zero outside).

*Derivatives* (stencil form, ``jax.custom_jvp``). Both operations are linear in
the field and depend on the displacement only through the weights. With
:math:`s = d/h` in cells and :math:`W_m = \prod_a W^{(m_a)}`, :math:`m` a
derivative order per axis, write :math:`R_m`, :math:`I_m` for remeshing and
interpolation with :math:`W_m`; then

.. math::
   \dot R_m(q, s) = R_m(\dot q, s) + \sum_a R_{m + e_a}(q\,\dot s_a, s),
   \qquad
   \dot I_m(f, s) = I_m(\dot f, s) + \sum_a \dot s_a\, I_{m + e_a}(f, s)

(a particle's displacement multiplies its strength before it is spread, and its
interpolated value after it is gathered). The tangent is the same
shifted-product sum with other kernel derivatives and is linear in
:math:`(\dot q, \dot s)`, so JAX transposes it for reverse mode without
differentiating the kernel polynomials, and a jvp of the jvp recurses to the
next orders. The common integer shift is piecewise constant (zero derivative).
Where a particle sits exactly on a knot of the kernel (e.g. zero displacement)
the kernel derivative follows the convention of
:meth:`~jvortex.core.kernels.Kernel.derivative` (exact for C1 kernels; zero for the
hat at its kinks).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable

import jax
import jax.numpy as jnp
from jax.custom_derivatives import SymbolicZero

from jvortex.core.grid import Grid
from jvortex.core.kernels import Kernel, get_kernel

METHODS = ("stencil", "scatter")

__all__ = ["Remesher", "StencilWeights", "make_remesher", "METHODS", "stencil_overflow"]


@dataclasses.dataclass(frozen=True)
class Remesher:
    r"""The pair of pure closures built by :func:`make_remesher`.

    ``remesh``: :math:`q_j = \sum_p q_p \prod_a W((x_{p,a} - x_{j,a})/h)`; ``interpolate``:
    :math:`f_p = \sum_j f_j \prod_a W((x_{p,a} - x_{j,a})/h)` at the particles
    :math:`x_p = x_i + d_i` (its transpose). ``remesh(q, disp)`` and ``interpolate(f, disp)``
    take fields with any leading component axes, ``(..., *grid.shape)``, and a displacement of
    shape ``(ndim, *grid.shape)``.
    """

    remesh: Callable
    interpolate: Callable
    kernel: Kernel
    method: str
    max_shift: int
    weights: Callable
    overflow: Callable


def make_remesher(grid: Grid, kernel: str | Kernel = "m4p", method: str = "stencil", max_shift: int = 2) -> Remesher:
    r"""Build remeshing and interpolation closures for ``grid``.

    Remeshing spreads particle strengths onto the nodes with the tensor-product kernel,
    :math:`q_j = \sum_p q_p \prod_a W((x_{p,a} - x_{j,a})/h)`, conserving :math:`\sum_j q_j` and the
    moments up to the kernel's order; interpolation is its transpose (Cottet & Koumoutsakos
    2000). The stencil and scatter forms agree to round-off.

    Args:
      grid: the grid.
      kernel: kernel name or :class:`~jvortex.core.kernels.Kernel`.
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
        reach = kernel.half_support - 1 + max_shift

        def weights(disp, dtype=None):
            return _stencil_weights(grid, kernel, disp, reach, disp.dtype if dtype is None else dtype)

        def overflow(disp, w=None):
            w = weights(disp) if w is None else w
            return jnp.max(jnp.abs(w.s)) > max_shift
    else:
        remesh = _scatter_remesh(grid, kernel)
        interp = _gather_interp(grid, kernel)

        def weights(disp, dtype=None):
            return None

        def overflow(disp, w=None):
            return jnp.zeros((), bool)
    return Remesher(remesh, interp, kernel, method, max_shift, weights, overflow)


# ----------------------------------------------------------------- helpers
def _cells(grid, disp):
    return disp / jnp.asarray(grid.h, disp.dtype)


def _bulk_shift(s):
    """Common integer shift per axis: the rounded mean displacement (no gradient)."""
    axes = tuple(range(1, s.ndim))
    return jax.lax.stop_gradient(jnp.round(jnp.mean(s, axis=axes))).astype(jnp.int32)


def stencil_overflow(grid: Grid, disp, max_shift: int):
    r"""Whether the stencil form cannot represent ``disp``: :math:`\max_{i,a}|d_{i,a}/h - n_a| > M`,
    with :math:`n_a` the common integer shift (the rounded mean of :math:`d_a/h`) and
    :math:`M` = ``max_shift``. A scalar boolean; traceable.
    """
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
#
# Derivatives: see the module docstring. Every operation below is a sum over
# derivative orders m (remesh_sum) or returns several orders at once (interp_multi),
# so that a tangent, itself such a sum, is one pass over memory.


def _offset_weights(grid, kernel, s, reach, a, order=0):
    """``W^(order)(s_a - o)`` for ``o = -reach .. reach`` stacked on a new leading axis."""
    offs = jnp.arange(-reach, reach + 1, dtype=s.dtype).reshape((-1,) + (1,) * grid.ndim)
    return kernel.derivative(s[a][None] - offs, order)


def _residual(grid, disp, dtype):
    s = _cells(grid, disp).astype(dtype)
    n0 = _bulk_shift(s)
    return s - n0.reshape((-1,) + (1,) * grid.ndim).astype(s.dtype), n0


@functools.partial(jax.tree_util.register_dataclass, data_fields=["s", "n0", "w"], meta_fields=[])
@dataclasses.dataclass(frozen=True)
class StencilWeights:
    r"""What one displacement fixes for the stencil form, computed once per Runge-Kutta stage.

    ``s``: the residual displacement in cells after the common shift ``(ndim, *shape)``; ``n0``: the
    common integer shift per axis (the rounded mean, no gradient); ``w``: per axis, the kernel
    weights :math:`W(s_a - o)` of every offset :math:`o = -r..r` stacked, ``(2r + 1, *shape)``.
    Remeshing, interpolation and the overflow check all read it; their derivatives are taken
    through the displacement by the custom rules (module docstring), never through these arrays.
    """

    s: Any
    n0: Any
    w: Any


def _stencil_weights(grid, kernel, disp, reach, dtype):
    s, n0 = _residual(grid, disp, dtype)
    s = jax.lax.stop_gradient(s)
    return StencilWeights(s, n0, tuple(_offset_weights(grid, kernel, s, reach, a) for a in range(grid.ndim)))


def _sum_offsets(grid, width, term, zero):
    """``sum over ks in [0, width)^ndim of term(ks)`` (an array or a tuple of arrays).

    The last axis' offsets are unrolled (static slices that XLA fuses); the
    others run in a ``fori_loop`` (measured 2-4x faster than unrolling them,
    and the program stays small whatever the reach). The loop body is a
    ``jax.checkpoint``: linearizing a loop stores every value its body computes
    from non-differentiated inputs for every iteration (here the slices of the
    weight stacks, ~60 grid-sized arrays per loop iteration), while the
    checkpointed body stores only the loop index and recomputes those slices in
    the backward loop, where XLA fuses them into the products.
    """
    n_loop = grid.ndim - 1

    def body(k, total):
        outer, kk = [], k
        for _ in range(n_loop):
            outer.append(kk % width)
            kk = kk // width
        outer = outer[::-1]
        for j in range(width):
            total = jax.tree_util.tree_map(jnp.add, total, term(tuple(outer) + (j,)))
        return total

    return jax.lax.fori_loop(0, width**n_loop, jax.checkpoint(body, prevent_cse=False), zero)


def _take(x, start, size):
    """Slice ``x`` (static when ``start`` is static, else ``dynamic_slice``)."""
    if all(isinstance(s_, int) for s_ in start):
        return jax.lax.slice(x, start, tuple(a + b for a, b in zip(start, size)))
    return jax.lax.dynamic_slice(x, start, size)


def _unit(m, a):
    """The derivative orders ``m`` plus one on axis ``a``."""
    return tuple(o + (b == a) for b, o in enumerate(m))


def _is_zero(t):
    return isinstance(t, SymbolicZero)


def _stencil_remesh(grid: Grid, kernel: Kernel, max_shift: int):
    reach = kernel.half_support - 1 + max_shift
    width = 2 * reach + 1
    nd = grid.ndim

    def value(fields, disp, pre, orders):
        """``sum_i remesh_{orders[i]}(fields[i], disp)`` for fields of one shape (``pre``: shared weights or None)."""
        q = fields[0]
        lead = q.ndim - nd
        s, n0 = (pre.s.astype(q.dtype), pre.n0) if pre is not None else _residual(grid, disp, q.dtype)

        def stack(a, m):
            if m == 0 and pre is not None:
                return pre.w[a].astype(q.dtype)
            return _offset_weights(grid, kernel, s, reach, a, m)

        # move the particles' birth nodes (and their weights) by the common shift, then gather with the residual
        w = {(a, m[a]): None for m in orders for a in range(nd)}
        w = {key: _shift_pad(grid, stack(*key), 1, n0, +1, reach) for key in w}
        items = [(_shift_pad(grid, f, lead, n0, +1, reach), m) for f, m in zip(fields, orders)]

        def term(ks):
            # the particle born at i - o sits at padded index i + (reach - o) = i + (width - 1 - k)
            start = tuple(width - 1 - k for k in ks)
            total = None
            for qp, m in items:
                val = _take(qp, (0,) * lead + start, q.shape)
                for a, k in enumerate(ks):
                    val = val * _take(w[a, m[a]], (k,) + start, (1,) + grid.shape)[0]
                total = val if total is None else total + val
            return total

        return _roll_periodic(grid, _sum_offsets(grid, width, term, jnp.zeros_like(q)), n0, +1)

    @functools.partial(jax.custom_jvp, nondiff_argnums=(3,))
    def remesh_sum(fields, disp, pre, orders):
        return value(fields, disp, pre, orders)

    def remesh_sum_jvp(orders, primals, tangents):
        # the shared weights' tangent is ignored: they are a function of disp, whose tangent is used
        (fields, disp, pre), (dfields, ddisp, _) = primals, tangents
        out = value(fields, disp, pre, orders)
        lin = {}  # derivative orders -> field (terms with equal orders share one pass)

        def add(m, f):
            lin[m] = f if m not in lin else lin[m] + f

        for df, m in zip(dfields, orders):
            if not _is_zero(df):
                add(m, df)
        if not _is_zero(ddisp):
            ds = _cells(grid, ddisp).astype(out.dtype)
            for f, m in zip(fields, orders):
                for a in range(nd):
                    add(_unit(m, a), f * ds[a])
        if not lin:
            return out, jnp.zeros_like(out)
        return out, remesh_sum(tuple(lin.values()), disp, pre, tuple(lin))

    remesh_sum.defjvp(remesh_sum_jvp, symbolic_zeros=True)

    def remesh(q, disp, weights=None):
        return remesh_sum((q,), disp, weights, ((0,) * nd,))

    return remesh


def _stencil_interp(grid: Grid, kernel: Kernel, max_shift: int):
    reach = kernel.half_support - 1 + max_shift
    width = 2 * reach + 1
    nd = grid.ndim

    def value(fields, disp, pre, orders):
        """``tuple(tuple(interpolate_m(f, disp) for m in ms) for f, ms in zip(fields, orders))`` in one pass."""
        f = fields[0]
        lead = f.ndim - nd
        s, n0 = (pre.s.astype(f.dtype), pre.n0) if pre is not None else _residual(grid, disp, f.dtype)
        w = {(a, m[a]): None for ms in orders for m in ms for a in range(nd)}
        w = {key: (pre.w[key[0]].astype(f.dtype) if key[1] == 0 and pre is not None
                   else _offset_weights(grid, kernel, s, reach, *key)) for key in w}
        padded = [_shift_pad(grid, _roll_periodic(grid, g, n0, -1), lead, n0, -1, reach) for g in fields]
        out_shape = f.shape[:lead] + grid.shape

        def term(ks):
            # node i + o of the particle born at i, o = k - reach: padded index i + k
            wk = {(a, m): (wa[ks[a]] if isinstance(ks[a], int) else
                           jax.lax.dynamic_index_in_dim(wa, ks[a], 0, keepdims=False)) for (a, m), wa in w.items()}
            outs = []
            for fp, ms in zip(padded, orders):
                base = _take(fp, (0,) * lead + tuple(ks), out_shape)
                for m in ms:
                    val = base
                    for a in range(nd):
                        val = val * wk[a, m[a]]
                    outs.append(val)
            return tuple(outs)

        zero = tuple(jnp.zeros(out_shape, f.dtype) for ms in orders for _ in ms)
        flat = iter(_sum_offsets(grid, width, term, zero))
        return tuple(tuple(next(flat) for _ in ms) for ms in orders)

    @functools.partial(jax.custom_jvp, nondiff_argnums=(3,))
    def interp_multi(f, disp, pre, orders):
        return value((f,), disp, pre, (orders,))[0]

    def interp_multi_jvp(orders, primals, tangents):
        (f, disp, pre), (df, ddisp, _) = primals, tangents
        need = list(orders)
        if not _is_zero(ddisp):
            need += [m2 for m in orders for m2 in (_unit(m, a) for a in range(nd)) if m2 not in need]
        if _is_zero(df):
            vals, lin = value((f,), disp, pre, (tuple(need),))[0], [None] * len(orders)
        else:  # the tangent's interpolate_m(df) in the same pass (it is linear in df with weights of disp only)
            vals, lin = value((f, df), disp, pre, (tuple(need), orders))
        vals = dict(zip(need, vals))
        out = tuple(vals[m] for m in orders)
        tan = list(lin)
        if not _is_zero(ddisp):
            ds = _cells(grid, ddisp).astype(f.dtype)
            for i, m in enumerate(orders):
                for a in range(nd):
                    t = ds[a] * vals[_unit(m, a)]
                    tan[i] = t if tan[i] is None else tan[i] + t
        return out, tuple(jnp.zeros_like(o) if t is None else t for o, t in zip(out, tan))

    interp_multi.defjvp(interp_multi_jvp, symbolic_zeros=True)

    def interpolate(f, disp, weights=None):
        return interp_multi(f, disp, weights, ((0,) * nd,))[0]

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
    def remesh(q, disp, weights=None):
        lead = q.shape[: q.ndim - grid.ndim]
        combos = _combinations(_scatter_indices(grid, kernel, disp, q.dtype))
        # one scatter over all taps: (taps, ...) indices and values
        idx = tuple(jnp.stack([c[0][a] for c in combos]) for a in range(grid.ndim))
        vals = jnp.stack([q * c[1] for c in combos], axis=len(lead))
        out = jnp.zeros_like(q)
        return out.at[(Ellipsis,) + idx].add(vals, mode="drop")

    return remesh


def _gather_interp(grid: Grid, kernel: Kernel):
    def interpolate(f, disp, weights=None):
        total = jnp.zeros_like(f)
        for idx, w in _combinations(_scatter_indices(grid, kernel, disp, f.dtype)):
            vals = f.at[(Ellipsis,) + idx].get(mode="fill", fill_value=0)
            total = total + w * vals
        return total

    return interpolate
