r"""Time-step selection: the Lagrangian CFL number, not :math:`|u|\Delta t/h`, limits a vortex method.

Particles move along the flow, so the step is limited by how much the flow map deforms over it,
:math:`\Delta t\|\nabla u\|_\infty \le C` (Cottet & Koumoutsakos 2000, ch. 2), plus the explicit
diffusion on unbounded axes and the reach of the stencil remesher.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from jvortex.core import spectral
from jvortex.solver.config import Config, operators

__all__ = ["dt_limits", "stable_dt"]


def dt_limits(config: Config, omega, nu, u_inf=None, cfl: float = 0.5) -> dict:
    r"""The time-step limits (floats) for the vorticity ``omega``:

    * ``lagrangian``: :math:`C/\|\nabla u\|_\infty` (Lagrangian CFL number ``cfl``);
    * ``diffusion``: unbounded axes only, :math:`h^2/(d_u\nu)` (explicit
      Euler stability of each half step; infinite on periodic grids, where
      diffusion is exact);
    * ``stencil``: stencil remeshing only,
      :math:`0.9(M - \tfrac12)h/\max|u - \bar u|` so particles stay within
      ``max_shift`` :math:`M` cells of the common shift.

    :math:`U_\infty` has no gradient and cancels in the stencil limit (the mean is removed): ``u_inf``
    changes no limit and is accepted for symmetry with the step.
    """
    grid = config.grid
    if not (cfl > 0 and math.isfinite(cfl)):
        raise ValueError(f"cfl={cfl!r}: must be finite and > 0")
    if not (float(nu) > 0 and math.isfinite(float(nu))):
        raise ValueError(f"nu={nu!r}: must be finite and > 0")
    ops = operators(config)
    omega = jnp.asarray(omega)
    if grid.all_periodic:  # the velocity and its gradient from one forward transform
        uh = ops.velocity.transform(spectral.rfft(grid, omega))
        u = spectral.irfft(grid, uh, omega.dtype)
        gu = spectral.gradient(grid, uh, omega.dtype)
    else:
        u = ops.solve(omega)
        gu = ops.gradient(u)
    limits = {}
    gmax = float(jnp.max(jnp.abs(gu)))
    limits["lagrangian"] = cfl / gmax if gmax > 0 else math.inf
    n_unb = sum(not p for p in grid.periodic)
    limits["diffusion"] = grid.h**2 / (n_unb * float(nu)) if n_unb else math.inf
    if config.remesh == "stencil":
        axes = tuple(range(1, u.ndim))
        dev = float(jnp.max(jnp.abs(u - jnp.mean(u, axis=axes, keepdims=True))))
        limits["stencil"] = 0.9 * (config.max_shift - 0.5) * grid.h / dev if dev > 0 else math.inf
    return limits


def stable_dt(config: Config, omega, nu, u_inf=None, cfl: float = 0.5) -> float:
    r"""The largest stable time step: the minimum of :func:`dt_limits`,
    :math:`\Delta t = \min\big(C/\|\nabla u\|_\infty,\ h^2/(d_u\nu),\ 0.9(M - \tfrac12)h/\max|u - \bar u|\big)`
    (the last two only where they apply).

    Raises:
      ValueError: when every limit is infinite (a flow at rest on a periodic grid).
    """
    dt = min(dt_limits(config, omega, nu, u_inf, cfl).values())
    if not math.isfinite(dt):
        raise ValueError("stable_dt: the flow is at rest and diffusion is exact; choose dt yourself")
    return dt
