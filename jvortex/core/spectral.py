r"""Fourier transforms on the periodic axes of a grid, and the operators that act on them.

One layer for everything spectral, so a step can reuse a transform instead of repeating it: the
diffusion's :math:`\hat\omega` feeds the first velocity solve; :math:`\nabla u` comes from
:math:`\hat u = i k\times\hat\omega/|k|^2` without transforming :math:`u` again; the impulse of a
field is read from its transform. Transforms are real (``rfftn``) over the grid axes, the last
axis halved.

Wavenumbers are generated inside the traced program from ``lax.broadcasted_iota``, never stored:
:math:`k_a = 2\pi m/L_a` with :math:`m` in ``fftfreq`` order (``rfftfreq`` on the last axis).
Odd derivatives drop the Nyquist mode of even axes (:math:`k = 0` there), so real fields stay real.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from jvortex.core.grid import Grid

__all__ = ["rfft", "irfft", "mode_index", "wavenumber", "k_squared", "inverse_laplacian", "derivative", "curl_inverse_laplacian",
           "gradient", "impulse", "spectral_shape", "two_thirds_mask", "solenoidal"]


def _axes(grid: Grid):
    return tuple(range(-grid.ndim, 0))


def spectral_shape(grid: Grid) -> tuple[int, ...]:
    """The shape of ``rfftn`` of a grid field: the last axis halved, ``n // 2 + 1``."""
    return grid.shape[:-1] + (grid.shape[-1] // 2 + 1,)


def rfft(grid: Grid, f):
    """``rfftn`` of ``f`` ``(..., *grid.shape)`` over the grid axes."""
    return jnp.fft.rfftn(f, axes=_axes(grid))


def irfft(grid: Grid, fh, dtype=None):
    """``irfftn`` over the grid axes back to ``grid.shape``, in ``dtype`` (default: the real dtype of ``fh``)."""
    out = jnp.fft.irfftn(fh, s=grid.shape, axes=_axes(grid))
    return out if dtype is None else out.astype(dtype)


def mode_index(grid: Grid, axis: int):
    r"""The integer mode numbers :math:`m` along ``axis`` (``int32``, ``rfftfreq`` order on the last axis,
    ``fftfreq`` elsewhere), broadcastable to :func:`spectral_shape`; :math:`k_a = 2\pi m/L_a`."""
    n = grid.shape[axis]
    last = axis == grid.ndim - 1
    shape = [1] * grid.ndim
    shape[axis] = n // 2 + 1 if last else n
    i = jax.lax.broadcasted_iota(jnp.int32, tuple(shape), axis)
    return i if last else jnp.where(i <= (n - 1) // 2, i, i - n)


def wavenumber(grid: Grid, axis: int, dtype, zero_nyquist: bool = False):
    r"""Angular wavenumbers :math:`k_a` along ``axis``, broadcastable to :func:`spectral_shape`,
    generated from iota (:func:`mode_index`)."""
    n = grid.shape[axis]
    m = mode_index(grid, axis)
    if zero_nyquist and n % 2 == 0:
        m = jnp.where(jnp.abs(m) == n // 2, 0, m)
    return m.astype(dtype) * jnp.asarray(2 * math.pi / grid.length[axis], dtype)


def k_squared(grid: Grid, dtype):
    r""":math:`|k|^2 = \sum_a k_a^2` (Nyquist modes kept), broadcast to :func:`spectral_shape`."""
    return sum(wavenumber(grid, a, dtype) ** 2 for a in range(grid.ndim))


def inverse_laplacian(grid: Grid, dtype):
    r""":math:`1/|k|^2`, zero at :math:`k = 0` (the mean of :math:`\psi` is free)."""
    k2 = k_squared(grid, dtype)
    nz = k2 > 0
    return jnp.where(nz, 1 / jnp.where(nz, k2, 1), 0)


def derivative(grid: Grid, fh, axis: int):
    r""":math:`\widehat{\partial_a f} = i k_a\hat f` (Nyquist mode dropped)."""
    k = wavenumber(grid, axis, fh.real.dtype, zero_nyquist=True)
    return 1j * k * fh


def curl_inverse_laplacian(grid: Grid, wh):
    r""":math:`\hat u = \widehat{\nabla\times(-\Delta)^{-1}\omega} = i k\times\hat\omega/|k|^2`, the transform of the
    velocity induced by ``wh`` (2-D: ``wh`` of a scalar, :math:`\hat u = (ik_y, -ik_x)\hat\omega/|k|^2`;
    3-D: ``(3, ...)``). Returns ``(d, *spectral_shape)``."""
    rdt = wh.real.dtype
    inv = inverse_laplacian(grid, rdt)
    if grid.ndim == 2:
        psi = wh * inv
        return jnp.stack([derivative(grid, psi, 1), -derivative(grid, psi, 0)])
    psi = wh * inv
    d = lambda c, a: derivative(grid, psi[c], a)  # noqa: E731
    return jnp.stack([d(2, 1) - d(1, 2), d(0, 2) - d(2, 0), d(1, 0) - d(0, 1)])


def gradient(grid: Grid, fh, dtype=None):
    r""":math:`\partial_a f` of a field given by its transform ``fh`` ``(..., *spectral_shape)``: shape
    ``(..., ndim, *grid.shape)`` (e.g. :math:`\partial_j u_i` from :math:`\hat u`, one inverse transform
    per component and axis, none forward)."""
    lead = fh.ndim - grid.ndim
    parts = [irfft(grid, derivative(grid, fh, a), dtype) for a in range(grid.ndim)]
    return jnp.stack(parts, axis=lead)


def two_thirds_mask(grid: Grid, dtype):
    r"""The 2/3 rule's mask on :func:`spectral_shape`: 1 where every :math:`|m_a| < n_a/3`, else 0
    (Orszag 1971, J. Atmos. Sci. 28, 1074): the retained band of a quadratic product computed on the
    nodes, the modes its aliases do not reach from inputs in the same band."""
    keep = None
    for a in range(grid.ndim):
        ok = 3 * jnp.abs(mode_index(grid, a)) < grid.shape[a]
        keep = ok if keep is None else keep & ok
    return keep.astype(dtype)


def solenoidal(grid: Grid, fh):
    r"""The divergence-free part of a 3-D field from its transform ``fh`` ``(3, *spectral_shape)``:
    :math:`\hat f - k(k\cdot\hat f)/|k|^2` (the Leray projection; the mean is kept). The Nyquist modes of
    even axes, which the odd derivatives drop (module docstring), are dropped here too: they carry no
    velocity, and a projection with :math:`k = 0` there would keep their divergence."""
    rdt = fh.real.dtype
    keep = None
    for a in range(grid.ndim):
        n = grid.shape[a]
        if n % 2 == 0:
            ok = jnp.abs(mode_index(grid, a)) != n // 2
            keep = ok if keep is None else keep & ok
    k = [wavenumber(grid, a, rdt) for a in range(grid.ndim)]
    div = sum(k[a] * fh[a] for a in range(grid.ndim))  # k . f (the i's cancel)
    inv = inverse_laplacian(grid, rdt)
    out = jnp.stack([fh[a] - k[a] * div * inv for a in range(grid.ndim)])
    return out if keep is None else out * keep.astype(rdt)


def impulse(grid: Grid, wh):
    r"""The node sums :math:`\sum_j x_j\,\omega_j\,h^d` of a 2-D field from its transform (Parseval):
    the 2-D impulse :math:`(\sum y\omega, -\sum x\omega)h^2` of :func:`jvortex.core.diagnostics.impulse`,
    equal to round-off, without an inverse transform.

    With :math:`\hat c_a` the DFT of the node coordinate along axis :math:`a` (a function of that
    axis only), :math:`\sum_j x_{a,j}\omega_j = \frac1N\sum_k \overline{\hat c_a(k)}\hat\omega(k)`,
    where only the line :math:`k_b = 0` (:math:`b \ne a`) contributes.
    """
    if grid.ndim != 2:
        raise ValueError("spectral impulse: 2-D only")
    rdt = wh.real.dtype
    n0, n1 = grid.shape
    N = n0 * n1

    def coord_hat(axis, length):
        n = grid.shape[axis]
        x = grid.lower[axis] + grid.spacing[axis] * jnp.arange(n, dtype=rdt)
        return jnp.fft.fft(x) if length == n else jnp.fft.rfft(x)

    # axis 0 (x): the column k1 = 0 holds every k0, no Hermitian pairing
    cx = coord_hat(0, n0)
    sx = jnp.real(jnp.sum(jnp.conj(cx) * wh[:, 0])) * n1 / N
    # axis 1 (y, halved): the row k0 = 0; modes 0 < k1 < n1/2 stand for their conjugate pairs too
    cy = coord_hat(1, n1 // 2 + 1)
    w = jnp.full(n1 // 2 + 1, 2.0, rdt).at[0].set(1.0)
    if n1 % 2 == 0:
        w = w.at[-1].set(1.0)
    sy = jnp.sum(w * jnp.real(jnp.conj(cy) * wh[0, :])) * n0 / N
    vol = grid.cell_volume
    return jnp.stack([sy, -sx]) * vol
