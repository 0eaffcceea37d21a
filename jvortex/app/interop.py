"""Interoperability with jax-cfd (https://github.com/google/jax-cfd).

* :func:`to_jax_cfd_grid` / :func:`from_jax_cfd_grid` convert grids. jax-cfd
  stores cell-centred values at ``lower + (i + 1/2) h``; jvortex nodes sit at
  ``lower + i h``. On a periodic grid the two sample the same torus, so
  fields carry over as arrays (shifted by half a cell, which only matters when
  comparing against an analytic formula).
* :func:`filtered_vorticity` draws jax-cfd's random initial condition
  (``initial_conditions.filtered_velocity_field``) and returns its vorticity,
  computed spectrally, as a jvortex field.
* :func:`spectral_resample` moves a periodic field between resolutions by
  truncating or zero-padding its Fourier series.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jvortex.core.grid import Grid
from jvortex.core.operators import wavenumbers

__all__ = ["to_jax_cfd_grid", "from_jax_cfd_grid", "filtered_vorticity", "spectral_resample"]


def to_jax_cfd_grid(grid: Grid):
    """The ``jax_cfd.base.grids.Grid`` covering the same periodic box."""
    from jax_cfd.base import grids

    if not grid.all_periodic:
        raise ValueError(f"grid.boundary={grid.boundary!r}: jax-cfd grids here are periodic")
    return grids.Grid(grid.shape, domain=tuple(zip(grid.lower, grid.upper)))


def from_jax_cfd_grid(cfd_grid) -> Grid:
    """The periodic jvortex :class:`Grid` covering a jax-cfd grid's domain."""
    lower = tuple(float(lo) for lo, _ in cfd_grid.domain)
    upper = tuple(float(up) for _, up in cfd_grid.domain)
    return Grid(tuple(cfd_grid.shape), lower, upper, "periodic")


def filtered_vorticity(grid: Grid, seed: int = 0, max_velocity: float = 7.0, peak_wavenumber: float = 4.0,
                       dtype=jnp.float32):
    """Vorticity of jax-cfd's ``filtered_velocity_field`` on a periodic 2-D grid.

    The velocity components (staggered in jax-cfd) are treated as samples on
    the periodic grid; the vorticity :math:`\\partial_x v - \\partial_y u` is
    taken spectrally and its Nyquist modes dropped, so the field is exactly
    periodic and band-limited.
    """
    from jax_cfd.base import initial_conditions

    if grid.ndim != 2:
        raise ValueError(f"grid.ndim={grid.ndim}: filtered_vorticity is 2-D")
    cfd_grid = to_jax_cfd_grid(grid)
    v = initial_conditions.filtered_velocity_field(jax.random.PRNGKey(seed), cfd_grid, max_velocity, peak_wavenumber)
    u, w = (jnp.asarray(c.data, jnp.float64 if jax.config.jax_enable_x64 else jnp.float32) for c in v)
    kx, ky = (jnp.asarray(k) for k in wavenumbers(grid, zero_nyquist=True))
    oh = 1j * kx * jnp.fft.rfftn(w) - 1j * ky * jnp.fft.rfftn(u)
    # drop the Nyquist row and column so the field is exactly band-limited (resamples losslessly)
    keep = [np.abs(k) < np.pi / h - 1e-9 for k, h in zip(wavenumbers(grid), grid.spacing)]
    oh = oh * jnp.asarray(keep[0] & keep[1])
    return jnp.fft.irfftn(oh, s=grid.shape).astype(dtype)


def spectral_resample(field, shape):
    """Resample a periodic field to ``shape`` by Fourier truncation / zero padding (host, numpy)."""
    field = np.asarray(field)
    src = field.shape
    if len(shape) != field.ndim:
        raise ValueError(f"shape={shape!r}: expected {field.ndim} entries")
    fh = np.fft.fftn(field)
    out = np.zeros(shape, complex)
    idx_src, idx_dst = [], []
    for n_s, n_d in zip(src, shape):
        m = min(n_s, n_d)
        half = m // 2
        # the Nyquist mode of an even axis is dropped (it has no unique sign)
        keep = np.r_[0:half + 1, -half:0] if m % 2 else np.r_[0:half, -half + 1:0]
        idx_src.append(keep % n_s)
        idx_dst.append(keep % n_d)
    out[np.ix_(*idx_dst)] = fh[np.ix_(*idx_src)]
    scale = np.prod(shape) / np.prod(src)
    return np.real(np.fft.ifftn(out)) * scale
