r"""Open boundaries for bodies in a free stream: vorticity damping in an outflow band.

On an unbounded grid the velocity solver already treats the flow outside the
box as irrotational fluid moving at :math:`U_\infty`; what it cannot do is
hold the wake that leaves the box. Vorticity reaching the last cells would be
cut off abruptly (remeshing drops it, explicit diffusion loses it through the
edge). Instead it is damped smoothly in a band of ``width`` cells along every
unbounded edge, once per step:

.. math::  \omega \leftarrow \big(1 - s(x)^2\big)\,\omega,
           \qquad s = \max_a \frac{\max(0,\ w - d_a(x))}{w},

where :math:`d_a` is the distance in cells to the nearest edge along axis
:math:`a` and :math:`w` the band width, so the factor is 1 in the interior,
smooth at the band's inner edge and 0 on the box edge. The impulse
:math:`\int x\times\omega` removed this way is accumulated in the state
(``State.impulse_sink``) so that the vortical-impulse force
(:func:`jvortex.core.diagnostics.impulse_force`) stays exact.

The missing far wake changes the velocity near the body slightly, and so the
drag: the domain-size study in the ``cylinder-wake`` case measures it.
"""

from __future__ import annotations

import numpy as np

from jvortex.core.grid import Grid

__all__ = ["damping_mask", "damping_factor", "check_width"]


def damping_mask(grid: Grid, width: int) -> np.ndarray | None:
    r"""The multiplicative damping factor :math:`1 - s^2` on the grid, or ``None`` for ``width == 0``.

    :math:`s = \max_a \max(0, w - d_a)/w` over the unbounded axes :math:`a`, with :math:`d_a` the
    distance in cells to the nearer edge along :math:`a` and :math:`w` = ``width``: 1 inside, 0 on
    the box edge. A numpy array of ``grid.shape``.

    Raises:
      ValueError: for a negative width or one that leaves no interior.
    """
    width = check_width(grid, width)
    if width == 0:
        return None
    s = np.zeros(grid.shape)
    for a, (n, periodic) in enumerate(zip(grid.shape, grid.periodic)):
        if periodic:
            continue
        i = np.arange(n)
        dist = np.minimum(i, n - 1 - i).astype(float)
        sa = np.clip((width - dist) / width, 0.0, 1.0)
        shape = [1] * grid.ndim
        shape[a] = n
        s = np.maximum(s, sa.reshape(shape))
    return 1.0 - s**2


def check_width(grid: Grid, width: int) -> int:
    """``width`` as an int after the checks of :func:`damping_mask` (static: safe under tracing)."""
    damping_mask_shape_check(grid, int(width))
    return int(width)


def damping_mask_shape_check(grid: Grid, width: int) -> None:
    """Raise the errors of :func:`damping_mask` for ``width`` without building the mask."""
    if width < 0:
        raise ValueError(f"damping_width={width!r}: must be >= 0 cells")
    if width == 0:
        return
    if grid.all_periodic:
        raise ValueError(f"damping_width={width!r}: outflow damping needs an unbounded axis; this grid is periodic")
    for a, (n, periodic) in enumerate(zip(grid.shape, grid.periodic)):
        if not periodic and 2 * width >= n:
            raise ValueError(f"damping_width={width!r}: the bands would cover the whole axis {a} ({n} nodes)")


def damping_factor(grid: Grid, width: int, dtype):
    r"""The factor :math:`1 - s^2` of :func:`damping_mask`, generated in the traced program (one 1-D iota per
    unbounded axis, broadcast), so a jitted step holds no grid-sized constant. ``None`` for ``width == 0``."""
    import jax
    import jax.numpy as jnp

    width = check_width(grid, width)
    if width == 0:
        return None
    s = None
    for a, (n, periodic) in enumerate(zip(grid.shape, grid.periodic)):
        if periodic:
            continue
        shape = [1] * grid.ndim
        shape[a] = n
        i = jax.lax.broadcasted_iota(dtype, tuple(shape), a)
        dist = jnp.minimum(i, n - 1 - i)
        sa = jnp.clip((width - dist) / width, 0.0, 1.0)
        s = sa if s is None else jnp.maximum(s, sa)
    return 1.0 - s**2
