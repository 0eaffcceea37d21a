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
  the box; the default :math:`\varepsilon = 2h`.
* **Mixed** grids, periodic along some axes and free space along the others (a periodic span for
  wakes, columns and rings; a shear layer periodic in its plane): Fourier series on the periodic
  axes (wavenumber :math:`k_p`, :math:`\kappa = |k_p|`), the zero-padded convolution on the free
  ones. Per periodic mode the stream function solves :math:`(\kappa^2 - \Delta_f)\hat\psi = \hat\omega`
  (:math:`\Delta_f` the Laplacian on the :math:`d_f` free axes), with the same isotropic Gaussian
  regularisation of order :math:`2m` as the free-space kernels,
  :math:`\hat\zeta_{2m}(k) = e^{-s}\sum_{j<m}s^j/j!`, :math:`s = (\kappa^2 + |k_f|^2)\varepsilon^2/2`.
  The order-2 kernel is :math:`G_2 = e^{-\kappa^2\varepsilon^2/2}\,g_\varepsilon * G_\kappa` with
  :math:`G_\kappa` the free-space Green's function of :math:`\kappa^2 - \Delta_f` and :math:`g_\varepsilon`
  the Gaussian of variance :math:`\varepsilon^2` on the free axes; since
  :math:`(\kappa^2 - \Delta_f)G_2 = e^{-\kappa^2\varepsilon^2/2}g_\varepsilon`, the higher orders are
  :math:`G_{2m} = G_2 + e^{-\kappa^2\varepsilon^2/2}\sum_{j=1}^{m-1}\frac{(\varepsilon^2/2)^j}{j!}
  (\kappa^2 - \Delta_f)^{j-1}g_\varepsilon`.

  One free axis (:math:`y`; 2-D with one periodic axis, 3-D with two), :math:`\kappa > 0`:
  :math:`G_2 = \frac{1}{4\kappa}\big[e^{-\kappa|y|}\mathrm{erfc}\,A + e^{\kappa|y|}\mathrm{erfc}\,B\big]`,
  :math:`A, B = (\kappa\varepsilon^2 \mp |y|)/(\sqrt2\varepsilon)`, and
  :math:`\partial_y G_2 = \frac{\mathrm{sign}\,y}{4}\big[-e^{-\kappa|y|}\mathrm{erfc}\,A + e^{\kappa|y|}\mathrm{erfc}\,B\big]`
  (the products evaluated with ``erfcx``, :math:`e^{\kappa|y|}\mathrm{erfc}\,B =
  \mathrm{erfcx}(B)\,e^{-\kappa^2\varepsilon^2/2 - y^2/2\varepsilon^2}`); :math:`\kappa = 0`:
  :math:`\partial_y G_2 = -\tfrac12\mathrm{erf}(y/\sqrt2\varepsilon)`, so the mean over the periodic
  axes induces :math:`\mp\tfrac12` of its circulation per period at :math:`y \to \pm\infty`, as a
  vortex sheet does.

  Two free axes (3-D with one periodic axis), :math:`\kappa = 0`: the 2-D free-space kernel above;
  :math:`\kappa > 0`: by the heat kernel, :math:`G_2(r) = \int_{\varepsilon^2/2}^\infty
  e^{-\kappa^2 t - r^2/4t}\frac{dt}{4\pi t}`, evaluated by Gauss-Legendre quadrature in
  :math:`\ln t` for :math:`r < r_s = (8 + \kappa\varepsilon)\varepsilon`, and beyond it
  :math:`G_2 = K_0(\kappa r)/2\pi`, :math:`\partial_r G_2 = -\kappa K_1(\kappa r)/2\pi` (the rest,
  :math:`\int_0^{\varepsilon^2/2}`, is below :math:`e^{-(r - \kappa\varepsilon^2)^2/2\varepsilon^2}`
  of it: the two agree to 2e-14 at :math:`r_s`).

  The velocity :math:`u = \nabla\times\psi` takes :math:`ik` on the periodic axes and the analytic
  derivative of the kernel on the free ones (sampled, never differentiated on the doubled box, where
  the sampled kernel has a kink at the wrap), so one transform of :math:`\omega` (doubled along the
  free axes only), a few products and one inverse give :math:`u`. The error is
  :math:`O(\varepsilon^{2m})` as in free space; ``order`` and ``sigma`` as there. The 3-D
  reprojections (:meth:`VelocitySolver.solenoidal_part`, :mod:`jvortex.core.reprojection`) are not available on
  mixed grids.

**Constants.** Periodic wavenumbers are generated in the traced program
(:mod:`jvortex.core.spectral`). The free-space (and mixed) kernel's transform is computed once per grid in
float64 (numpy) and handed over in the run's dtype by :meth:`VelocitySolver.constants` (cached per
dtype); a compiled step takes it as an argument (``green=``), so it is not baked into the program.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import erf as jerf
from scipy.special import erf, erfc, erfcx, k0, k1, sici

from jvortex.core import spectral
from jvortex.core.grid import Grid

__all__ = ["make_velocity_solver", "VelocitySolver", "UNBOUNDED_ORDERS"]

UNBOUNDED_ORDERS = {2: (2, 4, 6), 3: (2, 4)}


def _check_omega(grid, omega):
    want = grid.shape if grid.ndim == 2 else (3,) + grid.shape
    if tuple(omega.shape) != want:
        raise ValueError(f"omega.shape={tuple(omega.shape)!r}: expected {want!r} for this grid")


class VelocitySolver:
    r"""``velocity(omega, green=None) -> u``: :math:`u = \nabla\times\psi`, :math:`-\Delta\psi = \omega` on a grid.

    Built by :func:`make_velocity_solver`; a pure callable (no state). ``omega`` has shape
    ``grid.shape`` in 2-D and ``(3, *grid.shape)`` in 3-D; ``u`` has shape ``(ndim, *grid.shape)``.

    * :meth:`from_transform` (periodic grids): ``u`` from :math:`\hat\omega` (no forward transform);
      :meth:`transform` the velocity's own transform :math:`\hat u`, from which
      :func:`jvortex.core.spectral.gradient` gives :math:`\nabla u` with inverse transforms only.
    * :meth:`constants` (unbounded and mixed grids): the kernel transform to pass as ``green``, in a dtype.
    """

    def __init__(self, grid: Grid, order: int | None, sigma: float, curl: str = "kernel"):
        self.grid, self.order, self.sigma, self.curl = grid, order, sigma, curl
        self.periodic = grid.all_periodic
        self.mixed = not (grid.all_periodic or grid.all_unbounded)

    def __repr__(self):
        return f"VelocitySolver({self.grid!r}, order={self.order}, sigma={self.sigma}, curl={self.curl!r})"

    # ------------------------------------------------------------- periodic
    def transform(self, wh):
        r""":math:`\hat u = i k\times\hat\omega/|k|^2` from :math:`\hat\omega` (periodic grids)."""
        return spectral.curl_inverse_laplacian(self.grid, wh)

    def from_transform(self, wh, dtype=None):
        """The velocity on the grid from the vorticity's transform ``wh`` (periodic grids)."""
        if not self.periodic:
            raise ValueError("VelocitySolver.from_transform: periodic grids only")
        return spectral.irfft(self.grid, self.transform(wh), dtype)

    # ------------------------------------------------------------ unbounded
    def constants(self, dtype):
        r"""The transform of the regularised kernel on the doubled box, ``(d, *big spectral shape)``
        complex, for the real ``dtype`` (``None`` on periodic grids). Cached per dtype; on unbounded grids built on
        the device in ``dtype`` (:func:`_green_hat_on_device`). On mixed grids the box is doubled along the free
        axes only and the periodic axes hold the kernel's Fourier series (numpy float64, then cast)."""
        if self.periodic:
            return None
        if self.curl == "central":
            return _stream_green_hat_device(self.grid, self.order, self.sigma, jnp.dtype(dtype).name)
        return _green_hat_device(self.grid, self.order, self.sigma, jnp.dtype(dtype).name)

    def __call__(self, omega, green=None):
        grid = self.grid
        _check_omega(grid, omega)
        if self.periodic:
            return self.from_transform(spectral.rfft(grid, omega), omega.dtype)
        return self._unbounded(omega, green, None)

    def potential_constants(self, dtype):
        r"""The transform of the band-limited Green's function :meth:`solenoidal_part` uses, real, on the doubled
        box's spectral shape, for the real ``dtype`` (``None`` unless the grid is unbounded 3-D). Cached per dtype."""
        if not self.grid.all_unbounded or self.grid.ndim != 3:
            return None
        return _potential_green_hat_device(self.grid, jnp.dtype(dtype).name)

    def solenoidal_part(self, omega, green=None, potential=None):
        r"""``(u, omega_s)``, unbounded 3-D grids: the velocity (as :meth:`__call__`) and the solenoidal part
        :math:`\omega_s = \omega - \nabla\varphi`, :math:`\Delta\varphi = \nabla\cdot\omega` in free space,
        from the same zero-padded forward transform.

        :math:`\varphi = -G * \nabla\cdot\omega` with the band-limited free-space Green's function
        :math:`G(r) = \mathrm{Si}(k_c r)/(2\pi^2 r)`, :math:`k_c = \pi/h` (its transform is
        :math:`1/|k|^2` below the grid's cutoff and zero above: Hejlesen, Rasmussen, Chatelain & Walther
        2013's spectral kernel), the derivatives spectral on the doubled box:
        :math:`\widehat{\nabla\varphi} = k(k\cdot\hat\omega)\hat G`. The velocity's own regularised kernel
        would remove only the smoothed divergence (a Gaussian gradient field 4 h wide keeps 27 % of
        itself); this one removes it to the box's truncation. Inside the box only: the solenoidal part of a
        compact field reaches beyond it, and the box crops it (the step's default free-space reprojection is
        :func:`jvortex.core.reprojection.box_solenoidal`, which keeps the total vorticity and the impulse;
        ``Config(reprojection="spectral")`` selects this one).

        Not available on mixed periodic/unbounded grids (its band-limited Green's function per periodic mode is
        not implemented): a ``ValueError``.
        """
        grid = self.grid
        _check_omega(grid, omega)
        if self.mixed and grid.ndim == 3:
            raise ValueError(f"VelocitySolver.solenoidal_part: grid.boundary={grid.boundary!r}: the free-space "
                             "reprojection is not implemented on mixed periodic/unbounded grids (unbounded 3-D "
                             "grids only)")
        if self.periodic or grid.ndim != 3:
            raise ValueError("VelocitySolver.solenoidal_part: unbounded 3-D grids only (periodic grids reproject "
                             "with jvortex.core.spectral.solenoidal)")
        return self._unbounded(omega, green, self.potential_constants(omega.dtype) if potential is None else potential)

    def _unbounded(self, omega, green, potential):
        grid = self.grid
        rdt = omega.dtype
        big = _padded_shape(grid)
        axes = tuple(range(-grid.ndim, 0))
        K = self.constants(rdt) if green is None else green
        wh = jnp.fft.rfftn(omega, s=big, axes=axes)
        if self.curl == "central":
            return _central_curl(grid, jnp.fft.irfftn(K * wh, s=big, axes=axes)).astype(rdt)
        if grid.ndim == 2:
            uh = K * wh[None]
        else:
            uh = jnp.stack([K[1] * wh[2] - K[2] * wh[1], K[2] * wh[0] - K[0] * wh[2], K[0] * wh[1] - K[1] * wh[0]])
        if potential is not None:  # the gradient part through the same inverse transform
            k = _doubled_wavenumbers(grid, rdt)
            kw = (k[0] * wh[0] + k[1] * wh[1] + k[2] * wh[2]) * potential
            uh = jnp.concatenate([uh, jnp.stack([ka * kw for ka in k])])
        crop = (slice(None),) + tuple(slice(0, n) for n in grid.shape)
        out = jnp.fft.irfftn(uh, s=big, axes=axes)[crop].astype(rdt)
        return out if potential is None else (out[:3], omega - out[3:])


def _central_curl(grid: Grid, psi):
    r"""The central-difference curl :math:`u = D\times\psi`, :math:`(D_a f)_j = (f_{j+1} - f_{j-1})/2h`, on the box's
    nodes from the stream function ``psi`` ``(3, *doubled box)`` of the zero-padded convolution (which holds the
    free-space values one node beyond the box at index -1, the wrap, and ``n``)."""
    sl = (slice(None),) + tuple(slice(0, n + 2) for n in grid.shape)
    psi = jnp.roll(psi, 1, axis=(1, 2, 3))[sl]  # index i + 1 holds node i, for i = -1..n

    def d(f, a):
        hi = [slice(1, -1)] * 3
        lo = [slice(1, -1)] * 3
        hi[a], lo[a] = slice(2, None), slice(0, -2)
        return (f[tuple(hi)] - f[tuple(lo)]) / (2 * grid.spacing[a])

    return jnp.stack([d(psi[2], 1) - d(psi[1], 2), d(psi[0], 2) - d(psi[2], 0), d(psi[1], 0) - d(psi[0], 1)])


def make_velocity_solver(grid: Grid, order: int | None = None, sigma: float = 2.0,
                         curl: str = "kernel") -> VelocitySolver:
    r"""Return the pure ``velocity(omega) -> u`` for ``grid``: :math:`u = \nabla\times\psi`,
    :math:`-\Delta\psi = \omega` (without :math:`U_\infty`); a :class:`VelocitySolver`.

    Periodic grids: :math:`\hat u = i\,k\times\hat\omega/|k|^2`, exact. Unbounded grids:
    :math:`u = K_\varepsilon * \omega` by the zero-padded FFT convolution of Hockney & Eastwood
    (1988) with the regularised kernels of Hejlesen et al. (2013) (formulas in the module
    docstring), error :math:`O(\varepsilon^{2m})`. Mixed grids: Fourier series on the periodic axes,
    the zero-padded convolution on the free ones, with the kernels of the modified Helmholtz operator
    per periodic mode regularised the same way (module docstring), error :math:`O(\varepsilon^{2m})`.
    Safe to call inside ``jit``/``grad``/``vmap`` (its constants are numpy, or generated in the program).

    Args:
      grid: the grid; any periodic/unbounded combination of axes.
      order: unbounded and mixed grids, the order ``2m`` of the regularised kernel
        (2-D: 2, 4, 6; 3-D: 2, 4); ``None`` takes the highest.
      sigma: unbounded and mixed grids, the smoothing radius in grid spacings, ``eps = sigma * h`` (default 2). On a
        resolved Gaussian vortex (128^2, order 6, float64) ``sigma = 1`` errs by 7e-8 against 4e-6 for
        ``sigma = 2`` with the same order of convergence; below 1 the kernel is not resolved and the order
        drops to 2. A smaller radius also smears a body's vortex sheet less, which sets the added mass of a
        free body (:mod:`jvortex.bodies.coupling`): the free-body cases use 1.
      curl: unbounded 3-D grids, how :math:`u = \nabla\times\psi` is formed: ``"kernel"`` (default), the sampled
        analytic derivative of the regularised kernel (one transform per component); ``"central"``, the
        regularised stream function :math:`\psi = G_\varepsilon * \omega` (:math:`G_2 =
        \mathrm{erf}(\rho/\sqrt2)/4\pi r`, :math:`G_4 = G_2 + e^{-\rho^2/2}/(4\pi\varepsilon\sqrt{2\pi})`) on the box
        and one node beyond it, then second-order central differences. With ``"central"``, for any compact
        :math:`\omega` whose central divergence is zero on every node of the lattice, :math:`\sum u\times\omega = 0`
        exactly (the discrete :math:`\int u\times\omega = 0`; :mod:`jvortex.core.reprojection`), the property the
        conservative free-space step (``Config(conservative=True)``) needs; second order in h.
    """
    if curl not in ("kernel", "central"):
        raise ValueError(f"curl={curl!r}: allowed values are 'kernel' and 'central'")
    if curl == "central" and not (grid.all_unbounded and grid.ndim == 3):
        raise ValueError(f"curl='central': unbounded 3-D grids only (grid.boundary={grid.boundary!r}, "
                         f"ndim={grid.ndim})")
    if grid.all_periodic:
        return VelocitySolver(grid, None, None)
    if order is None:
        order = max(UNBOUNDED_ORDERS[grid.ndim])
    if order not in UNBOUNDED_ORDERS[grid.ndim]:
        raise ValueError(f"order={order!r}: allowed values in {grid.ndim}-D are {UNBOUNDED_ORDERS[grid.ndim]}")
    if not (sigma > 0 and math.isfinite(sigma)):
        raise ValueError(f"sigma={sigma!r}: must be a positive number of grid spacings")
    return VelocitySolver(grid, order, float(sigma), curl)


def _q(ndim, order, rho, xp=np):
    """The enclosed-circulation factor :math:`q_{2m}(\rho)` of the module docstring; ``xp``: ``numpy`` (float64 on the
    host) or ``jax.numpy`` (on the device, in ``rho``'s dtype)."""
    e = xp.exp(-(rho**2) / 2)
    if ndim == 2:
        poly = {2: 1.0, 4: 1 - rho**2 / 2, 6: 1 - rho**2 + rho**4 / 8}[order]
        return 1 - poly * e
    poly = {2: 1.0, 4: 1 - rho**2 / 2}[order]
    return (erf if xp is np else jerf)(rho / math.sqrt(2)) - math.sqrt(2 / math.pi) * rho * poly * e


def _padded_shape(grid: Grid) -> tuple[int, ...]:
    """The sizes of the zero-padded transform: doubled on unbounded axes, the grid's own on periodic ones."""
    return tuple(n if p else 2 * n for n, p in zip(grid.shape, grid.periodic))


def _separations(grid: Grid, axis: int) -> np.ndarray:
    """The node separations along an unbounded axis on the doubled periodic box: ``0..n-1``, then ``-n..-1`` (x h)."""
    m = 2 * grid.shape[axis]
    i = np.arange(m)
    return grid.spacing[axis] * np.where(i < m // 2, i, i - m)


@functools.lru_cache(maxsize=8)
def _green_hat(grid: Grid, order: int, sigma: float) -> np.ndarray:
    """The kernel transform in complex128 (numpy), once per (grid, order, sigma)."""
    if not grid.all_unbounded:
        return _mixed_green_hat(grid, order, sigma)
    eps = sigma * grid.h
    X = np.meshgrid(*[_separations(grid, a) for a in range(grid.ndim)], indexing="ij")
    r = np.sqrt(sum(x**2 for x in X))
    safe_r = np.where(r == 0, 1.0, r)
    q = _q(grid.ndim, order, r / eps)
    vol = grid.cell_volume
    if grid.ndim == 2:
        fac = np.where(r == 0, 0.0, q / (2 * np.pi * safe_r**2)) * vol
        kernel = [-X[1] * fac, X[0] * fac]  # u = K * omega (scalar omega)
    else:
        fac = np.where(r == 0, 0.0, q / (4 * np.pi * safe_r**3)) * vol
        kernel = [-X[i] * fac for i in range(3)]  # u = K x omega, K = -(x) q / (4 pi r^3)
    return np.stack([np.fft.rfftn(k) for k in kernel])


def _mirrored(f, axis: int):
    """An even function's octant samples ``f`` (separations ``0..n`` along ``axis``) extended to the doubled periodic
    box (``0..n-1``, then ``-n..-1``): the samples ``n-1..1`` appended in reverse."""
    n = f.shape[axis] - 1
    return jnp.concatenate([f, jnp.flip(jax.lax.slice_in_dim(f, 1, n, axis=axis), axis)], axis=axis)


def _green_hat_on_device(grid: Grid, order: int, sigma: float, dtype) -> jax.Array:
    r"""The kernel transform of an unbounded grid built on the device in the real ``dtype``: the radial factor
    :math:`q(
ho)/(2\pi r^2)` (2-D) or :math:`q(
ho)/(4\pi r^3)` (3-D), even in every axis, is evaluated on one
    octant of the doubled box (the separations :math:`0..n` per axis, 1/2^d of the box) and mirrored; each component
    is that factor times one separation (odd along its axis), transformed by ``rfftn``. Equal to :func:`_green_hat`
    to the dtype's round-off (``tests/core/test_poisson.py``)."""
    real = jnp.dtype(dtype)
    h = grid.h
    nd = grid.ndim
    octant = jnp.meshgrid(*[jnp.arange(n + 1, dtype=real) * h for n in grid.shape], indexing="ij", sparse=True)
    r = jnp.sqrt(sum(x**2 for x in octant))
    safe = jnp.where(r == 0, 1.0, r)
    power, norm = (2, 2 * math.pi) if nd == 2 else (3, 4 * math.pi)
    fac = jnp.where(r == 0, 0.0, _q(nd, order, safe / (sigma * h), jnp) / (norm * safe**power)) * grid.cell_volume
    for a in range(nd):
        fac = _mirrored(fac, a)
    seps = [jnp.asarray(_separations(grid, a), real).reshape([-1 if b == a else 1 for b in range(nd)])
            for a in range(nd)]
    comps = [-seps[1] * fac, seps[0] * fac] if nd == 2 else [-seps[i] * fac for i in range(3)]
    return jnp.stack([jnp.fft.rfftn(k) for k in comps])


@functools.lru_cache(maxsize=16)
def _green_hat_device(grid: Grid, order: int, sigma: float, dtype: str):
    cdt = jnp.result_type(jnp.dtype(dtype), jnp.complex64)
    with jax.ensure_compile_time_eval():  # a concrete device array even when first asked for inside a trace
        if grid.all_unbounded:  # built on the device (half the separations per axis evaluated)
            return _green_hat_on_device(grid, order, sigma, jnp.dtype(dtype)).astype(cdt)
        return jnp.asarray(_green_hat(grid, order, sigma).astype(cdt))


@functools.lru_cache(maxsize=8)
def _stream_green_hat(grid: Grid, order: int, sigma: float) -> np.ndarray:
    r"""The transform of the regularised free-space Green's function on the doubled box, real (it is even), float64:
    :math:`G_2 = \mathrm{erf}(\rho/\sqrt2)/(4\pi r)`, :math:`G_4 = G_2 + e^{-\rho^2/2}/(4\pi\varepsilon\sqrt{2\pi})`,
    :math:`\rho = r/\varepsilon` (:math:`-G'(r) = q_{2m}(\rho)/4\pi r^2`: the velocity kernel's potential)."""
    eps = sigma * grid.h
    X = np.meshgrid(*[_separations(grid, a) for a in range(3)], indexing="ij")
    rho = np.sqrt(sum(x**2 for x in X)) / eps
    safe = np.where(rho == 0, 1.0, rho)
    f = np.where(rho == 0, math.sqrt(2 / math.pi), erf(safe / math.sqrt(2)) / safe)
    if order == 4:
        f = f + np.exp(-(rho**2) / 2) / math.sqrt(2 * math.pi)
    return np.fft.rfftn(f / (4 * math.pi * eps) * grid.cell_volume).real


@functools.lru_cache(maxsize=16)
def _stream_green_hat_device(grid: Grid, order: int, sigma: float, dtype: str):
    with jax.ensure_compile_time_eval():
        return jnp.asarray(_stream_green_hat(grid, order, sigma).astype(dtype))


def _doubled_wavenumbers(grid: Grid, dtype):
    """The wavenumbers of the doubled box's real transform (Nyquist dropped), as the periodic doubled grid's."""
    big = Grid(tuple(2 * n for n in grid.shape), grid.lower,
               tuple(lo + 2 * length for lo, length in zip(grid.lower, grid.length)), "periodic")
    return [spectral.wavenumber(big, a, dtype, zero_nyquist=True) for a in range(grid.ndim)]


@functools.lru_cache(maxsize=8)
def _potential_green_hat(grid: Grid) -> np.ndarray:
    r"""The transform of the band-limited free-space Green's function :math:`G(r) = \mathrm{Si}(k_c r)/(2\pi^2 r)`,
    :math:`k_c = \pi/h`, sampled on the doubled box (real: :math:`G` is even), float64."""
    h = grid.h
    kc = math.pi / h
    big = tuple(2 * n for n in grid.shape)
    seps = [grid.spacing[a] * np.where(np.arange(m) < m // 2, np.arange(m), np.arange(m) - m) for a, m in enumerate(big)]
    X = np.meshgrid(*seps, indexing="ij")
    r = np.sqrt(sum(x**2 for x in X))
    si = sici(kc * r)[0]
    G = np.where(r == 0, kc / (2 * math.pi**2), si / (2 * math.pi**2 * np.where(r == 0, 1.0, r))) * grid.cell_volume
    return np.fft.rfftn(G).real


@functools.lru_cache(maxsize=16)
def _potential_green_hat_device(grid: Grid, dtype: str):
    with jax.ensure_compile_time_eval():
        return jnp.asarray(_potential_green_hat(grid).astype(dtype))


# --------------------------------------------------------------------------- mixed grids
def _gaussian_terms(nf: int, order: int, a, r, eps):
    r"""The terms of order :math:`2m > 2` and their radial derivative,
    :math:`e^{-a^2\varepsilon^2/2}\sum_{j=1}^{m-1}\frac{(\varepsilon^2/2)^j}{j!}(a^2 - \Delta_f)^{j-1}g_\varepsilon`
    with :math:`g_\varepsilon` the Gaussian of variance :math:`\varepsilon^2` on ``nf`` free axes
    (:math:`\Delta_f g = (r^2/\varepsilon^4 - n_f/\varepsilon^2)g`, :math:`\partial_r g = -rg/\varepsilon^2`,
    :math:`\partial_r\Delta_f g = rg((2 + n_f)/\varepsilon^4 - r^2/\varepsilon^6)`)."""
    m = order // 2
    e2 = eps**2
    g = np.exp(-(a**2) * e2 / 2 - r**2 / (2 * e2)) / (2 * np.pi * e2) ** (nf / 2)
    G = np.zeros(np.broadcast(a, r).shape)
    dG = np.zeros_like(G)
    if m >= 2:
        G = G + e2 / 2 * g
        dG = dG - r / 2 * g
    if m >= 3:
        lap = (r**2 / e2**2 - nf / e2) * g
        dlap = r * g * ((2 + nf) / e2**2 - r**2 / e2**3)
        G = G + e2**2 / 8 * (a**2 * g - lap)
        dG = dG + e2**2 / 8 * (-(a**2) * r / e2 * g - dlap)
    if m >= 4:
        raise ValueError(f"order={order!r}: the mixed kernels are implemented to order 6")
    return G, dG


def _kernel_1(order: int, eps: float, a, y):
    r"""``(G, dG/dy)`` of :math:`(a^2 - \partial_y^2)G = \zeta_\varepsilon` on one free axis (module docstring),
    ``a`` ``(U, 1)`` >= 0 and ``y`` ``(M,)`` broadcast, float64. ``G`` is set to zero where ``a = 0`` (it is
    only used multiplied by a periodic wavenumber, zero there)."""
    ay = np.abs(y)
    c = eps * math.sqrt(2)
    pos = a > 0
    ap = np.where(pos, a, 1.0)
    A = (ap * eps**2 - ay) / c
    B = (ap * eps**2 + ay) / c
    gauss = np.exp(-(ap**2) * eps**2 / 2 - y**2 / (2 * eps**2))
    # e^{-a|y|} erfc(A) and e^{a|y|} erfc(B), with erfcx where the plain product would under/overflow
    T1 = np.where(A > 0, erfcx(np.maximum(A, 0)) * gauss, np.exp(-ap * ay) * erfc(np.minimum(A, 0)))
    T2 = erfcx(B) * gauss
    G = np.where(pos, (T1 + T2) / (4 * ap), 0.0)
    dG = np.where(pos, np.sign(y) * (T2 - T1) / 4, -0.5 * erf(y / c))
    eG, edG = _gaussian_terms(1, order, a, ay, eps)
    return G + np.where(pos, eG, 0.0), dG + np.sign(y) * edG


#: the switch radius of the two-free-axis kernel, r_s = (SWITCH + a eps) eps (module docstring)
_SWITCH = 8.0


def _proper_time(a: float, r, eps: float):
    r"""``(G_2, dG_2/dr)`` on two free axes for :math:`a > 0` from the heat kernel,
    :math:`G_2 = \frac{1}{4\pi}\int_0^\infty \exp(-\alpha e^s - \beta e^{-s})\,ds` with
    :math:`t = \tfrac{\varepsilon^2}{2}e^s`, :math:`\alpha = a^2\varepsilon^2/2`, :math:`\beta = r^2/2\varepsilon^2`;
    composite Gauss-Legendre in :math:`s` (panels narrower than the peak's width :math:`(\alpha\beta)^{-1/4}`, up to
    where the integrand is :math:`e^{-40}` of its peak :math:`e^{-2\sqrt{\alpha\beta}}`)."""
    alpha = a**2 * eps**2 / 2
    beta = r**2 / (2 * eps**2)
    peak = math.sqrt(alpha * float(np.max(beta)))
    smax = max(math.log((2 * peak + 40.0) / alpha), 0.5)
    width = min(0.25, 1.0 / max(peak, 1e-300) ** 0.5)
    panels = int(math.ceil(smax / width))
    x, w = np.polynomial.legendre.leggauss(12)
    edges = np.linspace(0.0, smax, panels + 1)
    half = np.diff(edges)[:, None] / 2
    s = (edges[:-1, None] + half * (x[None] + 1)).ravel()
    w = (half * w[None]).ravel()
    e = np.exp(-alpha * np.exp(s)[None, :] - beta[:, None] * np.exp(-s)[None, :])
    G = e @ w / (4 * math.pi)
    dG = -(r / (4 * math.pi * eps**2)) * (e @ (w * np.exp(-s)))
    return G, dG


def _kernel_2(order: int, eps: float, a: float, r):
    r"""``(G, dG/dr)`` of :math:`(a^2 - \Delta_f)G = \zeta_\varepsilon` on two free axes (module docstring), ``a``
    a float >= 0, ``r`` an array. ``G`` is zero for ``a = 0`` (unused: multiplied by a zero wavenumber)."""
    if a == 0:
        safe = np.where(r == 0, 1.0, r)
        return np.zeros_like(r), np.where(r == 0, 0.0, -_q(2, order, r / eps) / (2 * math.pi * safe))
    G = np.empty_like(r)
    dG = np.empty_like(r)
    near = r < (_SWITCH + a * eps) * eps
    far = ~near
    G[far] = k0(a * r[far]) / (2 * math.pi)
    dG[far] = -a * k1(a * r[far]) / (2 * math.pi)
    r2, inv = np.unique(r[near] ** 2, return_inverse=True)  # the doubled box's 8-fold symmetry
    g, dg = _proper_time(a, np.sqrt(r2), eps)
    G[near], dG[near] = g[inv.ravel()], dg[inv.ravel()]
    eG, edG = _gaussian_terms(2, order, a, r, eps)
    return G + eG, dG + edG


def _mixed_green_hat(grid: Grid, order: int, sigma: float) -> np.ndarray:
    r"""The kernel transform of a mixed grid, ``(d, *spectral shape of the padded transform)`` complex128
    (cached by :func:`_green_hat`).

    Per periodic mode :math:`\kappa = |k_p|` (Nyquist modes included) the kernel :math:`G_\kappa` and its free
    gradient are sampled on the doubled free box and transformed there (x :math:`h^{d_f}`, the quadrature weight);
    :math:`\widehat{\partial_a G} = i k_a\hat G` on a periodic axis (zero at the Nyquist mode), the transform of the
    sampled analytic derivative on a free one. 2-D: ``(D_1 G, -D_0 G)``; 3-D: ``(D_0 G, D_1 G, D_2 G)``
    (:math:`u = \nabla G\times\omega`), laid out as ``rfftn`` lays out a real field (the last axis halved)."""
    nd = grid.ndim
    eps = sigma * grid.h
    per = [a for a in range(nd) if grid.periodic[a]]
    free = [a for a in range(nd) if not grid.periodic[a]]
    nf = len(free)
    kp = [2 * np.pi * np.fft.fftfreq(grid.shape[a], grid.spacing[a]) for a in per]
    Kp = np.meshgrid(*kp, indexing="ij")
    kappa, inv = np.unique(np.sqrt(sum(k**2 for k in Kp)), return_inverse=True)
    inv = inv.reshape(Kp[0].shape)
    Y = np.meshgrid(*[_separations(grid, a) for a in free], indexing="ij")
    r = np.sqrt(sum(y**2 for y in Y))
    safe = np.where(r == 0, 1.0, r)
    fax = tuple(range(1, nf + 1))
    if nf == 1:
        G, dG = _kernel_1(order, eps, kappa[:, None], Y[0][None])
        Gh = np.fft.fft(G, axis=1)
        Dh = [np.fft.fft(dG, axis=1)]
    else:
        G = np.empty((kappa.size,) + r.shape)
        dG = np.empty_like(G)
        for i, a in enumerate(kappa):
            G[i], dG[i] = _kernel_2(order, eps, float(a), r)
        Gh = np.fft.fftn(G, axes=fax)
        Dh = [np.fft.fftn(np.where(r == 0, 0.0, y / safe) * dG, axes=fax) for y in Y]
    del G, dG
    # to the grid's axis order: (periodic axes..., free axes...) -> (0, ..., nd - 1)
    perm = tuple(int(i) for i in np.argsort(per + free))
    spread = lambda f: np.transpose(f[inv], perm)  # noqa: E731  (U, *free) -> the padded grid's full spectrum
    last = _padded_shape(grid)[-1] // 2 + 1
    vol = grid.spacing[free[0]] ** nf
    D = [None] * nd
    for j, a in enumerate(free):
        D[a] = spread(Dh[j])[..., :last] * vol
    Gs = spread(Gh)[..., :last] * vol
    for j, a in enumerate(per):
        n = grid.shape[a]
        k = kp[j].copy()
        if n % 2 == 0:
            k[n // 2] = 0.0  # odd derivatives drop the Nyquist mode (real fields stay real)
        shape = [1] * nd
        shape[a] = n
        k = k.reshape(shape)[..., :last] if a == nd - 1 else k.reshape(shape)
        D[a] = 1j * k * Gs
    if nd == 2:
        return np.stack([D[1], -D[0]])
    return np.stack(D)
