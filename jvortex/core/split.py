r"""Dimension-split transport: advection one axis at a time, each sub-step a 1-D remesh.

Following Magni & Cottet (2012), J. Comput. Phys. 231, 152-172, and Cottet, Etancelin, Pérignon &
Picard (2014), ESAIM: M2AN 48, 1029-1060 (the HySoP scheme), the transport
:math:`\partial_t\omega + \nabla\cdot(u\,\omega) = 0` with a velocity frozen over the step is split
by direction. Along axis :math:`a` the particles, born on the nodes, move by

.. math:: d_i = \tau\,u_a\big(x_i + \tfrac{\tau}{2}u_a(x_i)\,e_a\big)
          \approx \tau\,u_a(x_i)\big(1 + \tfrac{\tau}{2}\partial_a u_a(x_i)\big)

(the midpoint rule, to the same second order, with :math:`\partial_a u_a` by fourth-order
differences instead of an interpolation) and are remeshed with the 1-D kernel :math:`W`,

.. math:: q_j = \sum_p q_p\,W\Big(\frac{x_p + d_p - x_j}{h}\Big)\quad\text{(along } e_a\text{ only)},

so one remesh costs :math:`d\cdot(2r + 1)` shifted products instead of :math:`(2r + 1)^d` for the
tensor form (:mod:`jvortex.core.remesh`). Each sub-step conserves :math:`\sum_j q_j` and the kernel's
moments along its axis exactly (a 1-D remesh of every line).

The step (:func:`jvortex.solver.stages.make_split_transport_stage`) orders the sub-steps
symmetrically (Strang 1968), :math:`X_{\Delta t/2}Y_{\Delta t/2}\cdots Y_{\Delta t/2}X_{\Delta t/2}`,
so the splitting error is second order in time, with the velocity of the midpoint of the step.

Here the building blocks: :func:`make_axis_remesher` returns the 1-D remesh and interpolation along an
axis; :func:`advect` applies a sequence of sub-steps.

Derivatives: plain JAX autodiff through the kernel's polynomial (its ``custom_jvp`` gives the kernel
derivative); the common integer shift (the rounded mean displacement, as in the tensor form) has zero
derivative. Each 1-D pass stores its :math:`2r + 1` weights for reverse mode.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp

from jvortex.core.grid import Grid
from jvortex.core.kernels import Kernel, get_kernel
from jvortex.core.operators import central_derivative, fd_derivative, fold_ends

__all__ = ["AxisRemesher", "make_axis_remesher", "advect"]


@dataclasses.dataclass(frozen=True)
class AxisRemesher:
    r"""The 1-D closures built by :func:`make_axis_remesher` for one grid and kernel.

    ``remesh(q, s, axis)``: :math:`q_j = \sum_p q_p W(s_p + p - j)` along ``axis`` (``s``: displacements in
    cells, grid-shaped; ``q``: ``(..., *grid.shape)``); ``interpolate(f, s, axis)``: its transpose,
    :math:`f(x_p + s_p h e_a)`; ``overflow(s)``: whether some :math:`|s - n_0| >` ``max_shift`` (:math:`n_0`
    the rounded mean), which the stencil cannot represent.
    """

    remesh: Callable
    interpolate: Callable
    overflow: Callable
    kernel: Kernel
    max_shift: int
    conservative: bool = False


def _bulk(s):
    return jax.lax.stop_gradient(jnp.round(jnp.mean(s))).astype(jnp.int32)


def _traced_shift(x, k, ax, periodic):
    """``x`` moved by the traced integer ``k`` along ``ax`` (zero fill where it does not wrap)."""
    rolled = jnp.roll(x, k, axis=ax)
    if periodic:
        return rolled
    n = x.shape[ax]
    src = jnp.arange(n) - k
    valid = ((src >= 0) & (src < n)).reshape((-1,) + (1,) * (x.ndim - ax - 1))
    return jnp.where(valid, rolled, 0)


def _pad(x, ax, reach, periodic):
    pad = [(0, 0)] * x.ndim
    pad[ax] = (reach, reach)
    return jnp.pad(x, pad, mode="wrap" if periodic else "constant")


def _moved(x, k, ax, reach, periodic):
    """``x`` padded by ``reach`` along ``ax`` and moved by the traced ``k``: ``out[i + reach] = x[i - k]``
    (wrapped on a periodic axis; zero outside an unbounded one, where what ``k`` moves past the edge stays
    within the padding)."""
    if periodic:
        return _pad(_traced_shift(x, k, ax, True), ax, reach, True)
    return _traced_shift(_pad(x, ax, reach, False), k, ax, False)


def make_axis_remesher(grid: Grid, kernel: str | Kernel = "m4p", max_shift: int = 2,
                       conservative: bool = False) -> AxisRemesher:
    r"""Build the 1-D remesh and interpolation along any axis of ``grid`` with ``kernel``.

    A particle moves at most ``max_shift`` cells from its node after the common integer shift :math:`n_0`
    (the rounded mean displacement over the grid), so node :math:`j` gathers from the particles born at
    :math:`j - n_0 - o`, :math:`|o| \le r =` ``half_support - 1 + max_shift``: :math:`2r + 1` shifted products
    of one padded array, which XLA fuses into one pass. On periodic axes indices wrap; on unbounded axes
    whatever leaves the box is dropped (and the field is zero outside it), unless ``conservative``: then what
    lands beyond an unbounded face is folded back onto the face's last two nodes (:func:`fold_ends`), so a
    remesh keeps the node sum and the first moment along its axis exactly, and :func:`advect`'s midpoint rule
    takes central differences (:func:`~jvortex.core.operators.central_derivative`); a common shift
    :math:`|n_0| > 2` then counts as an overflow (the fold's layers hold two cells of it).
    """
    kernel = get_kernel(kernel)
    reach = kernel.half_support - 1 + int(max_shift)
    nd = grid.ndim
    margin = reach + 2  # the folded layers: the stencil's reach and a common shift of up to 2

    def line_remesh(q, s, periodic, n0=None):
        """The remesh along the last axis (the fastest in memory)."""
        if conservative and not periodic and n0 is None:
            n0 = _bulk(s)
            pad = [(0, 0)] * (q.ndim - 1) + [(margin, margin)]
            out = line_remesh(jnp.pad(q, pad), jnp.pad(s, pad[-s.ndim:]), False, n0)
            return fold_ends(out, margin)
        n = q.shape[-1]
        n0 = _bulk(s) if n0 is None else n0
        r = (s - n0.astype(s.dtype)).astype(q.dtype)
        # the particles moved by the common shift first (birth node p -> p + n0), then gathered:
        # node j takes W(r_p - o) q_p from p = j - n0 - o
        qp = _moved(q, n0, q.ndim - 1, reach, periodic)
        rp = _moved(r, n0, r.ndim - 1, reach, periodic)
        total = None
        for o in range(-reach, reach + 1):
            w = kernel(rp[..., reach - o:reach - o + n] - o)
            part = qp[..., reach - o:reach - o + n] * w
            total = part if total is None else total + part
        return total

    def line_interpolate(f, s, periodic):
        """The interpolation along the last axis."""
        n = f.shape[-1]
        n0 = _bulk(s)
        r = (s - n0.astype(s.dtype)).astype(f.dtype)
        g = _moved(f, -n0, f.ndim - 1, reach, periodic)  # g[p + reach] = f[p + n0]
        total = None
        for o in range(-reach, reach + 1):  # f[p + n0 + o] W(r_p - o)
            part = g[..., reach + o:reach + o + n] * kernel(r - o)
            total = part if total is None else total + part
        return total

    def along(line_op):
        """``line_op`` applied along grid axis ``axis``: the axis is swapped to the last place and back (a 1-D
        pass along a slow axis costs 2-5x one along the last on CPUs; the two transposes cost less)."""

        def op(x, s, axis):
            periodic = grid.periodic[axis]
            if axis == nd - 1:
                return line_op(x, s, periodic)
            ax = x.ndim - nd + axis
            out = line_op(jnp.swapaxes(x, ax, -1), jnp.swapaxes(s, axis, -1), periodic)
            return jnp.swapaxes(out, ax, -1)

        return op

    remesh, interpolate = along(line_remesh), along(line_interpolate)

    def overflow(s):
        n0 = _bulk(s)
        over = jnp.max(jnp.abs(s - n0.astype(s.dtype))) > max_shift
        return over | (jnp.abs(n0) > 2) if conservative else over

    return AxisRemesher(remesh, interpolate, overflow, kernel, int(max_shift), bool(conservative))


def advect(rm: AxisRemesher, grid: Grid, q, u, steps, midpoint: bool = True):
    r"""Apply the 1-D sub-steps ``steps`` (a sequence of ``(axis, tau)``) to ``q`` in the frozen velocity
    ``u`` ``(ndim, *grid.shape)`` (physical units).

    Each sub-step moves the particles born on the nodes along :math:`e_a` by the midpoint rule,
    :math:`d = \tau u_a(x + \tfrac\tau2 u_a e_a) = \tau u_a(1 + \tfrac\tau2\partial_a u_a) + O(\tau^3)`
    (:math:`\partial_a u_a` by fourth-order differences; ``midpoint=False``: :math:`d = \tau u_a`, first
    order), and remeshes them along :math:`a`.

    On CPUs a sub-step that overflows the stencil leaves ``q`` as it is (the step records the failure), each pass
    the branch of a ``lax.cond`` (XLA CPU runs a chain of fused passes 2-10x slower; README, Speed, ``split``).

    Returns:
      ``(q, overflow)``: the remeshed strengths and whether a sub-step overflowed the stencil.
    """
    flags = []
    isolate = jax.default_backend() == "cpu"
    for axis, tau in steps:
        h = grid.spacing[axis]
        v = u[axis] * (tau / h)  # the displacement in cells at the node
        if midpoint:
            if rm.conservative and not grid.periodic[axis]:
                du = central_derivative(u[axis], axis, h)
            else:
                du = fd_derivative(u[axis], axis, h, grid.periodic[axis])
            v = v * (1 + (0.5 * tau) * du)
        flag = rm.overflow(v)
        flags.append(flag)
        if isolate:
            # on CPUs an overflowed sub-step (the run fails: the step records it) leaves q as it is; the branch
            # makes each 1-D pass a computation of its own: XLA CPU fuses a pass into the next one's wrap-around
            # (a concatenate) and runs a chain of passes 2-10x slower than the passes one by one
            q = jax.lax.cond(flag, lambda q, v: q, lambda q, v, axis=axis: rm.remesh(q, v, axis), q, v)
        else:  # elsewhere a branch's predicate would go to the host every pass
            q = rm.remesh(q, v, axis)
    return q, jnp.any(jnp.stack(flags)) if flags else jnp.zeros((), bool)
