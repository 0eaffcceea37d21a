r"""Velocity from vorticity (Biot-Savart), built once per grid.

The velocity is :math:`u = \nabla\times\psi` with :math:`-\Delta\psi = \omega`
(2-D: :math:`u = (\partial_y\psi, -\partial_x\psi)`, :math:`\omega` scalar;
3-D: :math:`\omega` a 3-vector). The free stream :math:`U_\infty` is added by
the solver, not here.

* **Periodic** grids: exact in Fourier space,
  :math:`\hat u = i\,k\times\hat\omega/|k|^2`, zero mean. Odd derivatives drop
  the Nyquist mode so real fields stay real; the result is divergence-free to
  round-off.
* **Unbounded** grids: free-space convolution :math:`u = K_\varepsilon * \omega`
  computed with the zero-padded FFT of Hockney & Eastwood (1988) on a doubled
  box, with the regularised kernels of Hejlesen, Rasmussen, Chatelain & Walther
  (2013), "A high order solver for the unbounded Poisson equation", J. Comput.
  Phys. 252. With :math:`\rho = r/\varepsilon`, Gaussian smoothing of order
  :math:`2m` gives the enclosed-circulation factor :math:`q_{2m}(\rho)`:

  2-D: :math:`K(x) = \frac{(-x_2, x_1)}{2\pi r^2} q(\rho)`,
  :math:`q_2 = 1 - e^{-\rho^2/2}`,
  :math:`q_4 = 1 - (1 - \rho^2/2) e^{-\rho^2/2}`,
  :math:`q_6 = 1 - (1 - \rho^2 + \rho^4/8) e^{-\rho^2/2}`.

  3-D: :math:`u = -\int \frac{(x-y)\,q(\rho)}{4\pi r^3}\times\omega(y)\,dy`,
  :math:`q_2 = \mathrm{erf}(\rho/\sqrt2) - \sqrt{2/\pi}\,\rho e^{-\rho^2/2}`,
  :math:`q_4 = \mathrm{erf}(\rho/\sqrt2) - \sqrt{2/\pi}\,\rho(1 - \rho^2/2)e^{-\rho^2/2}`.

  The error is :math:`O(\varepsilon^{2m})` for smooth vorticity well inside
  the box; the default :math:`\varepsilon = 2h`. Mixed periodic/unbounded
  grids are not supported yet.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
from scipy.special import erf

from jvortex.core.grid import Grid
from jvortex.core.operators import wavenumbers

__all__ = ["make_velocity_solver", "UNBOUNDED_ORDERS"]

UNBOUNDED_ORDERS = {2: (2, 4, 6), 3: (2, 4)}


def make_velocity_solver(grid: Grid, order: int | None = None, sigma: float = 2.0):
    r"""Return the pure closure ``velocity(omega) -> u`` for ``grid``: :math:`u = \nabla\times\psi`,
    :math:`-\Delta\psi = \omega` (without :math:`U_\infty`).

    Periodic grids: :math:`\hat u = i\,k\times\hat\omega/|k|^2`, exact. Unbounded grids:
    :math:`u = K_\varepsilon * \omega` by the zero-padded FFT convolution of Hockney & Eastwood
    (1988) with the regularised kernels of Hejlesen et al. (2013) (formulas in the module
    docstring), error :math:`O(\varepsilon^{2m})`.

    Args:
      grid: the grid; all axes periodic, or all unbounded.
      order: unbounded only, the order ``2m`` of the regularised kernel
        (2-D: 2, 4, 6; 3-D: 2, 4); ``None`` takes the highest.
      sigma: unbounded only, the smoothing radius in grid spacings, ``eps = sigma * h``.

    ``omega`` has shape ``grid.shape`` in 2-D and ``(3, *grid.shape)`` in 3-D;
    ``u`` has shape ``(ndim, *grid.shape)``.
    """
    if grid.all_periodic:
        return _periodic(grid)
    if grid.all_unbounded:
        if order is None:
            order = max(UNBOUNDED_ORDERS[grid.ndim])
        if order not in UNBOUNDED_ORDERS[grid.ndim]:
            raise ValueError(f"order={order!r}: allowed values in {grid.ndim}-D are {UNBOUNDED_ORDERS[grid.ndim]}")
        if not (sigma > 0 and math.isfinite(sigma)):
            raise ValueError(f"sigma={sigma!r}: must be a positive number of grid spacings")
        return _unbounded(grid, order, sigma)
    raise ValueError(
        f"grid.boundary={grid.boundary!r}: mixed periodic/unbounded axes are not supported by the "
        "velocity solver yet; use all 'periodic' or all 'unbounded'"
    )


def _check_omega(grid, omega):
    want = grid.shape if grid.ndim == 2 else (3,) + grid.shape
    if omega.shape != want:
        raise ValueError(f"omega.shape={omega.shape!r}: expected {want!r} for this grid")


def _periodic(grid: Grid):
    ks = [jnp.asarray(k) for k in wavenumbers(grid, zero_nyquist=True)]
    k2 = sum(jnp.asarray(k) ** 2 for k in wavenumbers(grid))
    inv_k2 = jnp.asarray(np.where(np.asarray(k2) == 0, 0.0, 1.0 / np.where(np.asarray(k2) == 0, 1.0, np.asarray(k2))))
    axes = tuple(range(-grid.ndim, 0))

    def velocity(omega):
        _check_omega(grid, omega)
        rdt = omega.dtype
        wh = jnp.fft.rfftn(omega, axes=axes)
        ik = [1j * k.astype(rdt) for k in ks]
        ik2 = inv_k2.astype(rdt)
        if grid.ndim == 2:
            uh = (ik[1] * wh * ik2, -ik[0] * wh * ik2)
        else:
            w = wh * ik2
            uh = (
                ik[1] * w[2] - ik[2] * w[1],
                ik[2] * w[0] - ik[0] * w[2],
                ik[0] * w[1] - ik[1] * w[0],
            )
        return jnp.stack([jnp.fft.irfftn(c, s=grid.shape, axes=axes).astype(rdt) for c in uh])

    return velocity


def _q(ndim, order, rho):
    e = np.exp(-(rho**2) / 2)
    if ndim == 2:
        poly = {2: 1.0, 4: 1 - rho**2 / 2, 6: 1 - rho**2 + rho**4 / 8}[order]
        return 1 - poly * e
    poly = {2: 1.0, 4: 1 - rho**2 / 2}[order]
    return erf(rho / np.sqrt(2)) - np.sqrt(2 / np.pi) * rho * poly * e


def _unbounded(grid: Grid, order: int, sigma: float):
    h = grid.h
    eps = sigma * h
    big = tuple(2 * n for n in grid.shape)
    # separations on the doubled periodic box: 0..n-1, then -n..-1
    seps = [h * np.where(np.arange(m) < m // 2, np.arange(m), np.arange(m) - m) for m in big]
    X = np.meshgrid(*seps, indexing="ij")
    r2 = sum(x**2 for x in X)
    r = np.sqrt(r2)
    safe_r = np.where(r == 0, 1.0, r)
    q = _q(grid.ndim, order, r / eps)
    vol = grid.cell_volume
    if grid.ndim == 2:
        fac = np.where(r == 0, 0.0, q / (2 * np.pi * safe_r**2)) * vol
        kernel = [-X[1] * fac, X[0] * fac]  # u = K * omega (scalar omega)
    else:
        fac = np.where(r == 0, 0.0, q / (4 * np.pi * safe_r**3)) * vol
        kernel = [-X[i] * fac for i in range(3)]  # u = K x omega, K = -(x) q / (4 pi r^3)
    khat = [jnp.asarray(np.fft.rfftn(k)) for k in kernel]
    axes = tuple(range(-grid.ndim, 0))
    crop = tuple(slice(0, n) for n in grid.shape)

    def velocity(omega):
        _check_omega(grid, omega)
        rdt = omega.dtype
        cdt = jnp.result_type(rdt, jnp.complex64)
        wh = jnp.fft.rfftn(omega, s=big, axes=axes)
        K = [k.astype(cdt) for k in khat]
        if grid.ndim == 2:
            uh = [K[0] * wh, K[1] * wh]
        else:
            uh = [
                K[1] * wh[2] - K[2] * wh[1],
                K[2] * wh[0] - K[0] * wh[2],
                K[0] * wh[1] - K[1] * wh[0],
            ]
        return jnp.stack([jnp.fft.irfftn(c, s=big, axes=axes)[crop].astype(rdt) for c in uh])

    return velocity
