r"""Differential operators on a :class:`~jvortex.core.grid.Grid`.

Spectral (exact for band-limited fields) on periodic axes, centred finite
differences with zero values outside the box on unbounded axes. Builders
precompute wavenumbers once per grid and return pure closures.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jvortex.core import spectral
from jvortex.core.grid import Grid

__all__ = ["wavenumbers", "fd_derivative", "central_derivative", "central_difference_zero", "fold_ends", "make_gradient", "make_curl", "make_diffusion", "Diffusion"]


def wavenumbers(grid: Grid, rfft: bool = True, zero_nyquist: bool = False) -> list[np.ndarray]:
    """Angular wavenumbers per axis, broadcastable to the (r)FFT of a grid field.

    The last axis uses ``rfftfreq`` when ``rfft`` is true. With
    ``zero_nyquist`` the Nyquist wavenumber of even axes is set to zero (used
    for odd derivatives, which must keep real fields real).
    """
    ks = []
    for a, (n, h) in enumerate(zip(grid.shape, grid.spacing)):
        last = a == grid.ndim - 1
        k = 2 * np.pi * (np.fft.rfftfreq(n, h) if (rfft and last) else np.fft.fftfreq(n, h))
        if zero_nyquist and n % 2 == 0:
            k = np.where(np.isclose(np.abs(k), np.pi / h), 0.0, k)
        shape = [1] * grid.ndim
        shape[a] = k.size
        ks.append(k.reshape(shape))
    return ks


def _extrapolate_ghosts(f, axis):
    """Two ghost nodes on each side by cubic extrapolation of the nearest four.

    Fields such as the velocity do not vanish at the edge of an unbounded box,
    so zero padding would fake a jump there; with cubic ghosts the centred
    stencil stays third-order accurate up to the edge.
    """
    n = f.shape[axis]
    t = lambda i: jax.lax.index_in_dim(f, i % n, axis)  # noqa: E731
    lo1 = 4 * t(0) - 6 * t(1) + 4 * t(2) - t(3)
    lo2 = 4 * lo1 - 6 * t(0) + 4 * t(1) - t(2)
    hi1 = 4 * t(-1) - 6 * t(-2) + 4 * t(-3) - t(-4)
    hi2 = 4 * hi1 - 6 * t(-1) + 4 * t(-2) - t(-3)
    return jnp.concatenate([lo2, lo1, f, hi1, hi2], axis=axis)


def fd_derivative(f, axis, h, periodic=False):
    """Fourth-order centred first derivative: wrapped ghosts on a periodic axis,
    cubic-extrapolated ghosts at the edges of an unbounded one."""
    g = jnp.pad(f, [(2, 2) if a == axis else (0, 0) for a in range(f.ndim)], mode="wrap") if periodic \
        else _extrapolate_ghosts(f, axis)
    n = f.shape[axis]

    def sl(k):
        return jax.lax.slice_in_dim(g, 2 + k, 2 + k + n, axis=axis)

    return (8 * (sl(1) - sl(-1)) - (sl(2) - sl(-2))) / (12 * h)


def central_derivative(f, axis, h):
    r"""Second-order centred first derivative :math:`(f_{j+1} - f_{j-1})/2h` along an unbounded ``axis``, the ghost
    nodes linearly extrapolated (one-sided at the ends). The midpoint rule of the conservative dimension-split step
    (:func:`jvortex.core.split.advect`): it matches the first-order effect of an M4'-type remesh, whose weights'
    slopes at the neighbouring nodes are :math:`\mp 1/2`."""
    n = f.shape[axis]
    t = lambda i: jax.lax.index_in_dim(f, i % n, axis)  # noqa: E731
    g = jnp.concatenate([2 * t(0) - t(1), f, 2 * t(-1) - t(-2)], axis=axis)
    return (jax.lax.slice_in_dim(g, 2, n + 2, axis=axis) - jax.lax.slice_in_dim(g, 0, n, axis=axis)) / (2 * h)


def central_difference_zero(f, axis: int, h: float):
    r""":math:`(f_{j+1} - f_{j-1})/2h` along array ``axis`` on the nodes of ``f``, ``f`` zero beyond its ends (a free-space
    field that vanishes outside its box: the conservative step's lattice differences)."""
    n = f.shape[axis]
    pad = [(0, 0)] * f.ndim
    pad[axis] = (1, 1)
    g = jnp.pad(f, pad)
    return (jax.lax.slice_in_dim(g, 2, n + 2, axis=axis) - jax.lax.slice_in_dim(g, 0, n, axis=axis)) / (2 * h)


def fold_ends(f, width: int, axis: int = -1):
    r"""Fold the ``width`` layers at each end of ``axis`` back onto the two nodes next to them, keeping the zeroth
    and first moments along the axis: what lies :math:`k` nodes beyond the last node goes to it with weight
    :math:`1 + k` and to the one before with weight :math:`-k` (:math:`x_{n-1} + kh = (1 + k)x_{n-1} - k x_{n-2}`),
    likewise at the first. Returns the core, ``width`` shorter at each end. Linear (its own transpose is the
    linear extrapolation of the core onto the layers)."""
    axis = axis % f.ndim
    m = f.shape[axis] - 2 * width
    core = jax.lax.slice_in_dim(f, width, width + m, axis=axis)
    k = jnp.arange(1, width + 1, dtype=f.dtype).reshape((-1,) + (1,) * (f.ndim - axis - 1))
    lo = jnp.flip(jax.lax.slice_in_dim(f, 0, width, axis=axis), axis)  # k = 1..width beyond node 0
    hi = jax.lax.slice_in_dim(f, width + m, f.shape[axis], axis=axis)  # k = 1..width beyond node m - 1
    first = jnp.sum((1 + k) * lo, axis=axis, keepdims=True)
    second = -jnp.sum(k * lo, axis=axis, keepdims=True)
    last = jnp.sum((1 + k) * hi, axis=axis, keepdims=True)
    before = -jnp.sum(k * hi, axis=axis, keepdims=True)
    zeros = [jnp.zeros_like(first)] * (m - 4)
    edge = jnp.concatenate([first, second, *zeros, before, last], axis=axis)
    return core + edge


def make_gradient(grid: Grid, method: str = "auto"):
    r"""Return ``grad(f) -> (..., ndim, *shape)``: derivatives of each field along each axis.

    Spectral (:math:`\widehat{\partial_a f} = i k_a\hat f`, Nyquist mode dropped) when every axis
    is periodic (``method="auto"`` or ``"spectral"``), the fourth-order centred finite difference
    :math:`(8(f_{i+1} - f_{i-1}) - (f_{i+2} - f_{i-2}))/(12h)` otherwise or with ``method="fd"``
    (cubic-extrapolated ghost nodes at unbounded edges, wrap on periodic axes). To differentiate a
    field whose transform is at hand, use :func:`jvortex.core.spectral.gradient` (no forward transform).
    """
    if method not in ("auto", "spectral", "fd"):
        raise ValueError(f"method={method!r}: allowed values are 'auto', 'spectral', 'fd'")
    if method == "spectral" and not grid.all_periodic:
        raise ValueError("method='spectral' needs every axis periodic")
    if grid.all_periodic and method != "fd":

        def grad(f):
            return spectral.gradient(grid, spectral.rfft(grid, f), f.dtype)

        return grad

    def grad_fd(f):
        lead = f.ndim - grid.ndim
        parts = [fd_derivative(f, lead + a, grid.h, grid.periodic[a]) for a in range(grid.ndim)]
        return jnp.stack(parts, axis=-grid.ndim - 1)

    return grad_fd


def make_curl(grid: Grid):
    r"""Return ``curl(v)`` by fourth-order centred finite differences on any grid.

    2-D: :math:`\nabla\times v = \partial_x v_y - \partial_y v_x` for ``v`` of
    shape ``(2, nx, ny)``; 3-D: the vector curl of ``(3, nx, ny, nz)``. Finite
    differences (wrapped on periodic axes) rather than spectral derivatives even
    on periodic grids: the fields curled here (penalization corrections) are
    only :math:`C^1` across a body's edge, where a spectral derivative rings.
    On a compactly supported field the sum of the result over the grid is zero
    to round-off (the stencil telescopes), so a curl never adds circulation.
    """
    nd = grid.ndim
    d = [lambda f, a=a: fd_derivative(f, a, grid.h, grid.periodic[a]) for a in range(nd)]

    def curl(v):
        if nd == 2:
            return d[0](v[1]) - d[1](v[0])
        return jnp.stack([d[1](v[2]) - d[2](v[1]), d[2](v[0]) - d[0](v[2]), d[0](v[1]) - d[1](v[0])])

    return curl


class Diffusion:
    r"""``diffuse(omega, nu_dt)``: one step of :math:`\partial_t\omega = \nu\Delta\omega` (:func:`make_diffusion`).

    :meth:`factor` is the exact spectral factor :math:`e^{-\nu\Delta t|k|^2}` on an all-periodic grid,
    for a caller that holds :math:`\hat\omega` already (:meth:`spectral`).
    """

    def __init__(self, grid: Grid):
        self.grid = grid
        self.per = [a for a in range(grid.ndim) if grid.periodic[a]]
        self.unb = [a for a in range(grid.ndim) if not grid.periodic[a]]

    def __repr__(self):
        return f"Diffusion({self.grid!r})"

    def factor(self, nu_dt, dtype):
        r""":math:`e^{-\nu\Delta t|k|^2}` on the rfft of an all-periodic grid (wavenumbers from iota)."""
        return jnp.exp(-jnp.asarray(nu_dt, dtype) * spectral.k_squared(self.grid, dtype))

    def spectral(self, wh, nu_dt):
        r"""The diffused transform :math:`e^{-\nu\Delta t|k|^2}\hat\omega` (all-periodic grids)."""
        return wh * self.factor(nu_dt, wh.real.dtype)

    def __call__(self, omega, nu_dt):
        grid, per, unb = self.grid, self.per, self.unb
        nd = grid.ndim
        lead = omega.ndim - nd
        out = omega
        if per and not unb:
            return spectral.irfft(grid, self.spectral(spectral.rfft(grid, omega), nu_dt), omega.dtype)
        if per:
            # mixed grids: the periodic axes moved to the end, each with its 1-D wavenumbers (broadcast)
            axes = tuple(lead + a for a in per)
            dst = tuple(range(out.ndim - len(per), out.ndim))
            moved = jnp.moveaxis(out, axes, dst)
            k2 = 0.0
            for j, a in enumerate(per):
                n, h = grid.shape[a], grid.spacing[a]
                last = j == len(per) - 1
                k = 2 * np.pi * (np.fft.rfftfreq(n, h) if last else np.fft.fftfreq(n, h))
                shape = [1] * len(per)
                shape[j] = k.size
                k2 = k2 + jnp.asarray((k**2).reshape(shape), omega.dtype)
            fh = jnp.fft.rfftn(moved, axes=dst) * jnp.exp(-nu_dt * k2)
            moved = jnp.fft.irfftn(fh, s=tuple(grid.shape[a] for a in per), axes=dst).astype(omega.dtype)
            out = jnp.moveaxis(moved, dst, axes)
        lap = 0.0
        for a in unb:
            ax = lead + a
            pad = [(0, 0)] * out.ndim
            pad[ax] = (1, 1)
            g = jnp.pad(out, pad)
            n = grid.shape[a]
            lap = lap + (jax.lax.slice_in_dim(g, 2, n + 2, axis=ax) - 2 * out + jax.lax.slice_in_dim(g, 0, n, axis=ax))
        return out + (nu_dt / grid.h**2) * lap


def make_diffusion(grid: Grid) -> Diffusion:
    r"""Return ``diffuse(omega, nu_dt)``: one step of :math:`\partial_t\omega = \nu\Delta\omega` (a :class:`Diffusion`).

    The Laplacian is a sum of commuting one-axis operators, so
    :math:`e^{\nu\Delta t\Delta} = \prod_a e^{\nu\Delta t\,\partial_a^2}` exactly:
    periodic axes get the exact spectral factor :math:`e^{-\nu\Delta t k_a^2}`,
    unbounded axes an explicit Euler step of the second-order 3-point
    Laplacian with zero values outside the box (stable for
    :math:`\nu\Delta t/h^2 \le 1/(2 d_u)`, :math:`d_u` the number of unbounded
    axes; see :func:`jvortex.solver.timestep.stable_dt`).
    """
    return Diffusion(grid)
