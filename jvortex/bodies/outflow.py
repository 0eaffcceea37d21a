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

__all__ = ["damping_mask"]


def damping_mask(grid: Grid, width: int) -> np.ndarray | None:
    r"""The multiplicative damping factor :math:`1 - s^2` on the grid, or ``None`` for ``width == 0``.

    :math:`s = \max_a \max(0, w - d_a)/w` over the unbounded axes :math:`a`, with :math:`d_a` the
    distance in cells to the nearer edge along :math:`a` and :math:`w` = ``width``: 1 inside, 0 on
    the box edge. A numpy array of ``grid.shape``.

    Raises:
      ValueError: for a negative width or one that leaves no interior.
    """
    width = int(width)
    if width < 0:
        raise ValueError(f"damping_width={width!r}: must be >= 0 cells")
    if width == 0:
        return None
    if grid.all_periodic:
        raise ValueError(f"damping_width={width!r}: outflow damping needs an unbounded axis; this grid is periodic")
    s = np.zeros(grid.shape)
    for a, (n, periodic) in enumerate(zip(grid.shape, grid.periodic)):
        if periodic:
            continue
        if 2 * width >= n:
            raise ValueError(f"damping_width={width!r}: the bands would cover the whole axis {a} ({n} nodes)")
        i = np.arange(n)
        dist = np.minimum(i, n - 1 - i).astype(float)
        sa = np.clip((width - dist) / width, 0.0, 1.0)
        shape = [1] * grid.ndim
        shape[a] = n
        s = np.maximum(s, sa.reshape(shape))
    return 1.0 - s**2
