r"""The free-space reprojection of a 3-D vorticity field in its box, conserving total vorticity and impulse.

Two forms: :func:`box_solenoidal` (the default step's, below) and :func:`compact_solenoidal` (the conservative
step's, ``Config(conservative=True)``; its docstring), whose central divergence is zero on every lattice node, the
box's faces and the layer beyond them included, by conjugate gradients.

Remeshing and stretching let :math:`\nabla\cdot\omega` drift from zero; the reprojection replaces
:math:`\omega` by :math:`\omega - \nabla\varphi` with :math:`\Delta\varphi = \nabla\cdot\omega`. In free space the
exact (whole-space) solenoidal part of a compact field is not compact: its gradient correction decays like a
multipole and reaches the box's faces, where the box crops it. Cropped, the field has a divergence sheet on
the faces, which the next reprojection sees and corrects again: on a Gaussian ring (a/R 0.2, a/h 2, float64,
inviscid, 500 steps of 0.01) the vorticity on the faces grew threefold every 100 steps to 38 % of the peak
with the free-space (band-limited) projection, and the projection changed the total vorticity
:math:`\int\omega` (zero for a compact solenoidal field) and the linear impulse
:math:`\tfrac12\int x\times\omega` it should keep.

This projection works in the box, with the potential zero on its outermost node layer and beyond
(homogeneous Dirichlet), and with second-order central differences in conservation form:

.. math::
   (G\varphi)_j = \frac{\varphi_{j+1} - \varphi_{j-1}}{2h}\ \text{on every node},\qquad
   (D\omega)_j = \frac{\omega_{j+1} - \omega_{j-1}}{2h}\ \text{on the interior nodes},\qquad
   D G\varphi = D\omega,\qquad \omega_s = \omega - G\varphi

(per axis; :math:`D = -G^T`). Then, exactly in the discrete sums (to round-off):

* :math:`D\omega_s = 0` on the interior nodes (the discrete solenoidal part, idempotent);
* :math:`\sum_j (G\varphi)_j = 0` along every grid line (it telescopes to the four zero values of
  :math:`\varphi` at and beyond the ends), so the node sum :math:`\sum\omega` is unchanged;
* :math:`\sum x\times G\varphi = 0` (each component is a sum along lines of :math:`G\varphi` weighted by a
  coordinate constant on those lines), so the linear impulse is unchanged.

:math:`DG` is the wide Laplacian :math:`(\varphi_{j+2} - 2\varphi_j + \varphi_{j-2})/4h^2` per axis, which
splits the interior nodes of each axis into two interleaved chains (odd and even nodes), each a Dirichlet
three-point Laplacian of spacing :math:`2h` diagonalised by the type-I discrete sine transform (eigenvalues
:math:`-\sin^2(\pi k/2(m+1))/h^2`, :math:`k = 1..m`); the 3-D solve is eight such tensor-product blocks, each
transform an FFT of the odd extension. Cost: one scalar forward and one inverse FFT of about the doubled box.

The price of the conservation is the order: a field sampled from a smooth gradient :math:`\nabla g` is removed
to :math:`O(h^2)`, not to round-off as a spectral projection would, and a resolved solenoidal field is changed
at :math:`O(h^2)` (the Gaussian ring's speed against Saffman's formula stayed at -0.64 % at a/R 0.1, a/h 3, and
moved from -0.29 % to -0.28 % at a/R 0.2, a/h 2). The central differences do not see the grid's checkerboard
(Nyquist) modes; the remesh kernels damp those. On the 500-step ring above (``benchmarks/ring_conservation.py``)
the vorticity on the faces stayed below 0.6 % of the peak, the node sum within 7.5e-8 of max|omega| x volume
and the impulse within 1.9e-4 (spectral: 38 %, 5.3e-6, 4.7e-3); what is left of the node sum is vorticity
crossing the faces, and of the impulse the interior scheme (a wider box, 6 cores + 0.2, changes it little:
2.2e-4).

**Mixed grids** (periodic along some axes, free along the others): along a periodic axis :math:`G` and
:math:`D` are the spectral derivative (its Nyquist mode dropped: still :math:`D = -G^T`) on every node, the
potential periodic; the free axes are as above. :math:`DG` is then diagonal in the sine transforms of the
chains along the free axes times the Fourier series along the periodic ones, with eigenvalues
:math:`\sum_\text{free}\lambda_\text{chain} - \sum_\text{periodic}k^2` (never zero: at least one axis is free),
so the same properties hold: the divergence is zero to round-off on the interior nodes (every node along the
periodic axes), the node sum and the node sum of :math:`x\times\omega` are unchanged (a spectral derivative sums
to zero along its periodic line).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.sparse.linalg import cg

from jvortex.core.diagnostics import impulse
from jvortex.core.grid import Grid
from jvortex.core.operators import central_difference_zero

__all__ = ["box_solenoidal", "box_divergence", "compact_solenoidal", "lattice_divergence"]


def _check(grid: Grid, omega):
    if grid.ndim != 3 or grid.all_periodic:
        raise ValueError(f"grid={grid!r}: the box reprojection is for 3-D grids with at least one unbounded axis "
                         "(periodic grids reproject with jvortex.core.spectral.solenoidal)")
    if tuple(omega.shape) != (3,) + grid.shape:
        raise ValueError(f"omega.shape={tuple(omega.shape)!r}: expected {(3,) + grid.shape!r} for this grid")
    small = [n for n, p in zip(grid.shape, grid.periodic) if not p and n < 5]
    if small:
        raise ValueError(f"grid.shape={grid.shape!r}: the box reprojection needs at least 5 nodes along each "
                         "unbounded axis")


def _interior(grid: Grid, f, axis: int, lo: int, hi: int):
    """``f`` sliced to ``[lo, n - hi)`` along ``axis`` and to the interior ``[1, n - 1)`` along the other unbounded
    axes (every node along the periodic ones)."""
    idx = [slice(None) if p else slice(1, -1) for p in grid.periodic]
    idx[axis] = slice(lo, f.shape[axis] - hi)
    return f[tuple(idx)]


def _spectral_derivative(grid: Grid, f, axis: int):
    r""":math:`\partial_a f` along the periodic ``axis`` by the real FFT, the Nyquist mode dropped."""
    n = f.shape[axis]
    m = np.fft.rfftfreq(n, 1.0 / n)
    if n % 2 == 0:
        m[-1] = 0.0
    shape = [1] * f.ndim
    shape[axis] = m.size
    ik = 1j * jnp.asarray((2 * math.pi / grid.length[axis] * m).reshape(shape), f.dtype)
    return jnp.fft.irfft(ik * jnp.fft.rfft(f, axis=axis), n=n, axis=axis).astype(f.dtype)


def box_divergence(grid: Grid, omega):
    r"""The divergence :math:`D\omega = \sum_a D_a\omega_a` on the interior nodes (module docstring): central
    differences :math:`(\omega_{a,j+1} - \omega_{a,j-1})/2h_a` along the unbounded axes, spectral along the periodic
    ones; shape ``n - 2`` along the unbounded axes and ``n`` along the periodic ones."""
    _check(grid, omega)
    out = 0.0
    for a in range(3):
        if grid.periodic[a]:
            out = out + _interior(grid, _spectral_derivative(grid, omega[a], a), a, 0, 0)
        else:
            out = out + (_interior(grid, omega[a], a, 2, 0) - _interior(grid, omega[a], a, 0, 2)) / (2 * grid.spacing[a])
    return out


def _dst1(x, axis: int):
    r"""Twice the type-I discrete sine transform along ``axis``, :math:`2\sum_{j=0}^{m-1} x_j\sin(\pi(j+1)(k+1)/(m+1))`,
    by the real FFT of the odd extension of period :math:`2(m+1)` (its own inverse up to :math:`1/2(m+1)`)."""
    x = jnp.moveaxis(x, axis, -1)
    m = x.shape[-1]
    zero = jnp.zeros(x.shape[:-1] + (1,), x.dtype)
    odd = jnp.concatenate([zero, x, zero, -x[..., ::-1]], axis=-1)
    out = -jnp.fft.rfft(odd, axis=-1).imag[..., 1:m + 1]
    return jnp.moveaxis(out.astype(x.dtype), -1, axis)


def _chain_eigenvalues(m: int, h: float) -> np.ndarray:
    """The eigenvalues of the Dirichlet three-point Laplacian of spacing 2h on a chain of ``m`` nodes."""
    return -np.sin(np.pi * np.arange(1, m + 1) / (2 * (m + 1))) ** 2 / h**2


def _periodic_eigenvalues(grid: Grid, axis: int) -> np.ndarray:
    r"""The eigenvalues :math:`-k^2` of the squared spectral derivative along a periodic axis on the real FFT's
    modes, zero at the dropped Nyquist mode."""
    n = grid.shape[axis]
    m = np.fft.rfftfreq(n, 1.0 / n) if axis == max(a for a in range(3) if grid.periodic[a]) else np.fft.fftfreq(n, 1.0 / n)
    if n % 2 == 0:
        m = np.where(np.abs(m) == n // 2, 0.0, m)
    return -(2 * np.pi / grid.length[axis] * m) ** 2


def _solve_wide_laplacian(grid: Grid, rhs):
    r""":math:`\varphi` on the interior nodes with :math:`\sum_a W_a\varphi = ` ``rhs``, :math:`W_a` the wide
    Dirichlet Laplacian along an unbounded axis :math:`a` (module docstring: per axis the odd and even chains, each
    by the sine transform) and the squared spectral derivative along a periodic one (by the FFT)."""
    free = [a for a in range(3) if not grid.periodic[a]]
    periodic = tuple(a for a in range(3) if grid.periodic[a])
    blocks = [(rhs, ())]  # (sub-array, ((axis, start), ...))
    for a in free:
        blocks = [(_dst1(jax.lax.slice_in_dim(arr, s, arr.shape[a], 2, axis=a), a), chains + ((a, s),))
                  for arr, chains in blocks for s in (0, 1)]
    phi = jnp.zeros(rhs.shape, rhs.dtype)
    for arr, chains in blocks:
        den = 0.0  # broadcast in the program from 1-D constants (never a constant of the grid's size)
        for a, _ in chains:
            shape = [1, 1, 1]
            shape[a] = arr.shape[a]
            den = den + jnp.asarray(_chain_eigenvalues(arr.shape[a], grid.spacing[a]).reshape(shape), arr.dtype)
        if periodic:
            fh = jnp.fft.rfftn(arr, axes=periodic)
            for a in periodic:
                lam = _periodic_eigenvalues(grid, a)
                shape = [1, 1, 1]
                shape[a] = lam.size
                den = den + jnp.asarray(lam.reshape(shape), arr.dtype)
            arr = jnp.fft.irfftn(fh / den, s=[arr.shape[a] for a in periodic], axes=periodic).astype(rhs.dtype)
        else:
            arr = arr / den
        for a, _ in chains:
            arr = _dst1(arr, a) * (1.0 / (2 * (arr.shape[a] + 1)))
        idx = [slice(None)] * 3
        for a, s in chains:
            idx[a] = slice(s, None, 2)
        phi = phi.at[tuple(idx)].set(arr)
    return phi


def box_solenoidal(grid: Grid, omega):
    r"""The solenoidal part of ``omega`` ``(3, *grid.shape)`` in the box, :math:`\omega - G\varphi` with
    :math:`DG\varphi = D\omega` and :math:`\varphi = 0` on the outermost node layer of every unbounded axis
    (periodic along the periodic axes; module docstring): the divergence :func:`box_divergence` of the result is
    zero to round-off, and its node sum and linear impulse (the node sum of :math:`\tfrac12 x\times\omega`, whose
    coordinate along a periodic axis is defined up to the period) equal those of ``omega`` to round-off. Linear;
    safe inside ``jit``/``grad``/``vmap``.""" 
    phi = _solve_wide_laplacian(grid, box_divergence(grid, omega))
    pad = [(0, 0) if p else (2, 2) for p in grid.periodic]  # zero layer + one ghost layer on the unbounded axes
    phi = jnp.pad(phi, pad)
    grad = []
    for a in range(3):
        if grid.periodic[a]:
            grad.append(_interior(grid, _spectral_derivative(grid, phi, a), a, 0, 0))
        else:
            grad.append((_interior(grid, phi, a, 2, 0) - _interior(grid, phi, a, 0, 2)) / (2 * grid.spacing[a]))
    return omega - jnp.stack(grad)


# ----------------------------------------------------------------------------------- the compact projection
# Everything below works on the free-space lattice: a field on the box is zero beyond it, and the central
# differences D_a f = (f_{j+1} - f_{j-1})/2h see those zeros. "ext" is the box and one node layer beyond it,
# where the divergence of a box field can be non-zero.


_central = central_difference_zero


def lattice_divergence(grid: Grid, omega):
    r"""The central divergence :math:`D\cdot\omega` of a box field (zero beyond the box) on every lattice node where it
    can be non-zero: the box and one node layer beyond it, shape ``grid.shape + 2``. Unbounded 3-D grids."""
    ext = jnp.pad(omega, ((0, 0), (1, 1), (1, 1), (1, 1)))
    return sum(_central(ext[a], a, grid.spacing[a]) for a in range(3))


def _gradient_on_box(grid: Grid, lam):
    r""":math:`-D\lambda` (the adjoint :math:`D^T\lambda` of the divergence) on the box's nodes, ``lam`` on ext."""
    return jnp.stack([-_central(lam, a, grid.spacing[a])[1:-1, 1:-1, 1:-1] for a in range(3)])


def _curl_on_box(grid: Grid, a):
    r"""The central curl :math:`D\times a` of a box field ``a`` on the box (zero beyond it)."""
    d = [[_central(a[i], j, grid.spacing[j]) for j in range(3)] for i in range(3)]
    return jnp.stack([d[2][1] - d[1][2], d[0][2] - d[2][0], d[1][0] - d[0][1]])


@functools.lru_cache(maxsize=8)
def _compact_constants(grid: Grid):
    """numpy float64 constants of :func:`compact_solenoidal`: the ext mask without edges and corners, the eight
    parity classes on it, the preconditioner's periodic box and inverse symbol, the bump whose curls restore the
    impulse."""
    shape = grid.shape
    ext = tuple(n + 2 for n in shape)
    box = np.pad(np.ones(shape), 1)
    rows = (box + sum(np.roll(box, s, axis=a) for a in range(3) for s in (1, -1)) > 0).astype(float)
    idx = np.indices(ext)
    parity = (idx[0] % 2) * 4 + (idx[1] % 2) * 2 + idx[2] % 2
    classes = np.stack([rows * (parity == c) for c in range(8)])
    per = tuple(m + (m % 2) + 6 for m in ext)  # even, a few nodes wider than ext (no wrap onto its own rows)
    k = np.meshgrid(*[2 * np.pi * np.fft.fftfreq(m) for m in per], indexing="ij", sparse=True)
    sym = sum((np.sin(kk) / h) ** 2 for kk, h in zip(k, grid.spacing))
    inv = np.where(sym < 1e-12 * sym.max(), 0.0, 1.0 / np.where(sym < 1e-12 * sym.max(), 1.0, sym))
    bump = np.ones(shape)
    for a, n in enumerate(shape):
        s = [1, 1, 1]
        s[a] = n
        bump = bump * (np.sin(np.pi * np.arange(n) / (n - 1)) ** 2).reshape(s)
    return rows, classes, per, inv[..., : per[2] // 2 + 1], bump


def compact_solenoidal(grid: Grid, omega, maxiter: int = 300):
    r"""The compact solenoidal part of a free-space 3-D ``omega`` ``(3, *grid.shape)``: the field
    :math:`\omega_s = \omega - v + \sum_k\mu_k\,D\times(e_k b)` supported in the box whose central divergence
    :math:`D\cdot\omega_s` (:func:`lattice_divergence`) is zero on **every** node of the lattice, the box's faces and
    the layer beyond them included, and whose linear impulse equals :math:`\omega`'s.

    :math:`v = D^T\lambda` restricted to the box is the least-norm box field with :math:`D\cdot v = D\cdot\omega`:
    :math:`\lambda` (on the box and one layer beyond) solves :math:`D P D^T\lambda = D\cdot\omega` (:math:`P` the
    restriction to the box), a Neumann-like problem that the box's separable sine transforms do not diagonalise,
    by conjugate gradients (``jax.scipy.sparse.linalg.cg``, differentiable by implicit differentiation)
    preconditioned by the inverse of :math:`DD^T` on a periodic box a few nodes wider (one FFT pair). Its null space,
    the eight parity classes of the central differences' decoupled sublattices, is removed from the right-hand side
    (each class's sum of :math:`D\cdot\omega` is zero for a box field, up to round-off). The impulse
    :math:`\tfrac12\sum x\times v` that the restriction :math:`P` leaves is given back by three exactly solenoidal
    compact fields :math:`D\times(e_k b)`, :math:`b = \prod_a\sin^2(\pi i_a/(n_a - 1))` (zero on the faces), whose
    impulse is :math:`e_k\sum b\,h^3` (:math:`\tfrac12\sum x\times(D\times a) = \sum a` for a compact :math:`a`).

    Then, to the solver's tolerance (``10 eps`` of :math:`\|\omega\|/h`):

    * :math:`\sum\omega_s = 0`: a compact field with zero central divergence has zero node sum
      (:math:`\sum_j\omega_i = -\sum x_i\,D\cdot\omega`), as a compact solenoidal field has zero integral;
    * :math:`\tfrac12\sum x\times\omega_s = \tfrac12\sum x\times\omega`;
    * with the central-curl velocity (``make_velocity_solver(curl="central")``), :math:`\sum u\times\omega_s = 0`:
      for any symmetric translation-invariant Green's function and commuting antisymmetric differences,
      :math:`\sum (D\times G\omega)\times\omega = \sum (D\times\phi)\times\phi` with :math:`\phi = G^{1/2}\omega`,
      whose terms are :math:`\phi_k D_k\phi_l - \phi_k D_l\phi_k`: each sums to zero by parts when
      :math:`D\cdot\phi = 0`. This is the discrete :math:`\int u\times\omega = 0` on which the conservation of the
      impulse rests; the box reprojection (:func:`box_solenoidal`) leaves the divergence of the outer node layer
      and so breaks it there.

    The conservative free-space step (``Config(conservative=True)``) applies it every step. Unbounded 3-D grids;
    safe inside ``jit``/``grad``/``vmap``. ``maxiter`` bounds the iterations (measured on the ring of the conservation
    check, 40 x 40 x 39: 28 per projection in float64, 2 in float32, whose tolerance is reached sooner; a conservative
    step cost 2.4x / 1.4x the default one on this CPU).
    """
    if grid.ndim != 3 or not grid.all_unbounded:
        raise ValueError(f"grid={grid!r}: the compact reprojection is for unbounded 3-D grids")
    if tuple(omega.shape) != (3,) + grid.shape:
        raise ValueError(f"omega.shape={tuple(omega.shape)!r}: expected {(3,) + grid.shape!r} for this grid")
    dtype = omega.dtype
    rows, classes, per, inv, bump = (jnp.asarray(c, dtype) if isinstance(c, np.ndarray) else c
                                     for c in _compact_constants(grid))
    ext = tuple(n + 2 for n in grid.shape)

    def restrict(lam):
        return rows * lam

    def operator(lam):  # D P D^T on the rows (symmetric positive semi-definite)
        return restrict(lattice_divergence(grid, _gradient_on_box(grid, restrict(lam))))

    def precondition(r):
        big = jnp.pad(restrict(r), [(0, p - e) for p, e in zip(per, ext)])
        out = jnp.fft.irfftn(jnp.fft.rfftn(big) * inv, s=per)[: ext[0], : ext[1], : ext[2]]
        return restrict(out.astype(dtype))

    b = restrict(lattice_divergence(grid, omega))
    b = b - jnp.einsum("c...,c->...", classes, jnp.einsum("c...,...->c", classes, b) / jnp.sum(classes, axis=(1, 2, 3)))
    atol = 10 * jnp.finfo(dtype).eps * jnp.sqrt(jnp.sum(omega**2)) / grid.h
    lam, _ = cg(operator, b, tol=0.0, atol=atol, maxiter=maxiter, M=precondition)
    v = _gradient_on_box(grid, restrict(lam))
    mu = impulse(grid, v) / (jnp.sum(bump) * grid.cell_volume)
    fix = _curl_on_box(grid, jnp.stack([m * bump for m in mu]))
    return omega - v + fix
