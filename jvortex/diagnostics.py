r"""Flow diagnostics: invariants and the Lagrangian CFL number.

With node volume :math:`v = h^d`:

* circulation :math:`\Gamma = \sum_j \omega_j v` (2-D; in 3-D the vector sum),
* linear impulse :math:`I = \int x\times\omega\,dx` in 2-D,
  :math:`I = (\int y\omega, -\int x\omega)`; in 3-D
  :math:`I = \tfrac12\int x\times\omega\,dx` (Saffman 1992, ch. 3),
* enstrophy :math:`\mathcal E = \int |\omega|^2 dx`,
* kinetic energy :math:`K = \tfrac12\int |u - U_\infty|^2 dx` over the box,
* :math:`\max|\omega|` and the Lagrangian CFL number
  :math:`\Delta t\,\|\nabla u\|_\infty` with
  :math:`\|\nabla u\|_\infty = \max_x\max_{ij}|\partial_j u_i|`.
"""

from __future__ import annotations

import jax.numpy as jnp

from .grid import Grid
from .operators import make_gradient
from .poisson import make_velocity_solver

__all__ = ["make_diagnostics", "DIAGNOSTICS"]

DIAGNOSTICS = ("circulation", "impulse", "enstrophy", "energy", "max_vorticity", "lagrangian_cfl")


def make_diagnostics(grid: Grid, velocity=None):
    """Return ``diagnostics(omega, dt) -> dict`` of the quantities in :data:`DIAGNOSTICS`.

    ``velocity`` is the closure of :func:`~jvortex.poisson.make_velocity_solver`
    (built here when not given).
    """
    velocity = velocity or make_velocity_solver(grid)
    grad = make_gradient(grid)
    vol = grid.cell_volume
    mesh = grid.mesh()

    def diagnostics(omega, dt):
        dtype = omega.dtype
        x = [jnp.asarray(m, dtype) for m in mesh]
        u = velocity(omega)
        if grid.ndim == 2:
            circ = jnp.sum(omega) * vol
            impulse = jnp.stack([jnp.sum(x[1] * omega), -jnp.sum(x[0] * omega)]) * vol
            enstrophy = jnp.sum(omega**2) * vol
            maxw = jnp.max(jnp.abs(omega))
        else:
            circ = jnp.sum(omega, axis=(1, 2, 3)) * vol
            cross = jnp.stack(
                [x[1] * omega[2] - x[2] * omega[1], x[2] * omega[0] - x[0] * omega[2], x[0] * omega[1] - x[1] * omega[0]]
            )
            impulse = 0.5 * jnp.sum(cross, axis=(1, 2, 3)) * vol
            enstrophy = jnp.sum(omega**2) * vol
            maxw = jnp.sqrt(jnp.max(jnp.sum(omega**2, axis=0)))  # sqrt outside: no 0 * inf in the gradient
        energy = 0.5 * jnp.sum(u**2) * vol
        lcfl = dt * jnp.max(jnp.abs(grad(u)))
        return {
            "circulation": circ,
            "impulse": impulse,
            "enstrophy": enstrophy,
            "energy": energy,
            "max_vorticity": maxw,
            "lagrangian_cfl": lcfl,
        }

    return diagnostics
