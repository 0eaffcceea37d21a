r"""Implicit Brinkman penalization of rigid bodies, and the forces it exerts.

The bodies are porous regions of the flow where the velocity is driven to the
body's rigid velocity (Angot, Bruneau & Fabrie 1999, Numer. Math. 81, 497-520;
in vorticity form with remeshed particles: Coquerelle & Cottet 2008, J.
Comput. Phys. 227, 9121-9137; Rossinelli et al. 2010, J. Comput. Phys. 229,
3316-3333). One implicit Euler step of
:math:`\partial_t u = \lambda\sum_i\chi_i(\bar u_i - u)` gives

.. math::  u_\lambda = \frac{u + \lambda\Delta t\sum_i\chi_i\bar u_i}{1 + \lambda\Delta t\sum_i\chi_i},
           \qquad \omega \leftarrow \omega + \nabla\times(u_\lambda - u),

with :math:`\chi_i = H_\varepsilon(\phi_i)` the smoothed Heaviside of the
body's level set (:func:`jvortex.bodies.levelset.heaviside`). The update is
unconditionally stable for any :math:`\lambda \ge 0`, and
:math:`u_\lambda\to\bar u` where :math:`\chi = 1` as
:math:`\lambda\Delta t\to\infty`; one term enforces both the normal and the
tangential no-slip condition. Vorticity inside the bodies is kept (the seed:
discarding it would break the circulation budget).

**Circulation budget.** :math:`u_\lambda - u` vanishes away from the bodies,
so the curl of it (:func:`jvortex.core.operators.make_curl`) sums to zero over the
grid: penalization generates vorticity of zero net circulation, a sheet on
the fluid side and its opposite in the body. Transport and remeshing conserve
circulation; only diffusion through the edge of an unbounded box and the
outflow damping (:mod:`jvortex.bodies.outflow`) remove any.

**Forces** (per unit fluid density, :math:`\rho_f = 1`). The penalization
force on the fluid is :math:`\lambda\chi_i(\bar u_i - u_\lambda)`; the fluid
inside body :math:`i` has momentum :math:`|S_i|\bar u_i`, so the hydrodynamic
force and torque on the body are (momentum exchange)

.. math::  F_i = \int\lambda\chi_i(u_\lambda - \bar u_i)\,dx
                 + \frac{d}{dt}\int\chi_i\bar u_i\,dx, \qquad
           M_i = \int (x - X_i)\times\lambda\chi_i(u_\lambda - \bar u_i)\,dx
                 + J_i\dot\Omega_i + m_i\times\dot V_i,

where the interior momentum :math:`\int\chi_i\bar u_i = |S_i|V_i + \Omega_i\hat z\times m_i`
has the rate :math:`|S_i|\dot V_i + \dot\Omega_i\hat z\times m_i - \Omega_i^2 m_i`, with
:math:`|S_i| = \int\chi_i`, the first moment :math:`m_i = \int\chi_i(x - X_i)` (zero
when :math:`X_i` is the mask's centroid) and :math:`J_i = \int\chi_i|x - X_i|^2`; the
accelerations are taken at :math:`t^n` (an :math:`O(\Delta t)` approximation of
the interior's acceleration over the step). Summed over the bodies,
:math:`\sum_i\lambda\chi_i(u_\lambda - \bar u_i) = (u - u_\lambda)/\Delta t`.
3-D: forces only (the torques are zero for now).

The vortical impulse :math:`I = \int x\times\omega` gives the total force again
(:func:`jvortex.core.diagnostics.impulse_force`). It is not independent of the
momentum exchange: in 2-D the impulse of :math:`\nabla\times v` is
:math:`\int v`, so the penalization changes :math:`I` by exactly
:math:`-\Delta t\sum_i F_i` (minus the interior terms); the agreement of the
two measures how well transport, diffusion, remeshing and the box edges
conserve the impulse.
"""

from __future__ import annotations

import jax.numpy as jnp

from jvortex.bodies.fields import BodyFields, grid_period
from jvortex.core.grid import Grid
from jvortex.core.operators import make_curl

__all__ = ["make_penalization", "penalized_velocity", "grid_period"]


def penalized_velocity(u, chis, ubars, lam_dt):
    r""":math:`u_\lambda = (u + \lambda\Delta t\sum_i\chi_i\bar u_i)/(1 + \lambda\Delta t\sum_i\chi_i)`.

    ``chis`` are the masks ``(n, *shape)`` and ``ubars`` the rigid velocity
    fields ``(n, d, *shape)`` of the bodies (stacked arrays or sequences). Where one mask is 1,
    :math:`|u_\lambda - \bar u| = |u - \bar u|/(1 + \lambda\Delta t)`.
    """
    den = 1 + lam_dt * sum(chis)
    return (u + lam_dt * sum(c * ub for c, ub in zip(chis, ubars))) / den


def make_penalization(grid: Grid):
    r"""Return ``penalize(u, fields, lam, dt, inertia=True) -> (d_omega, forces, torques)``.

    One implicit Brinkman update (Angot, Bruneau & Fabrie 1999; in vorticity form Coquerelle &
    Cottet 2008) with the masks :math:`\chi_i` of the step's
    :class:`~jvortex.bodies.fields.BodyFields` (``fields``):
    :math:`d\omega = \nabla\times(u_\lambda - u)` with :math:`u_\lambda` of
    :func:`penalized_velocity`, and each body's momentum-exchange force
    :math:`F_i = \int\lambda\chi_i(u_\lambda - \bar u_i)\,dx + \frac{d}{dt}\int\chi_i\bar u_i\,dx`
    and torque (module docstring).

    Args (of the closure):
      u: the flow velocity ``(d, *grid.shape)`` including :math:`U_\infty`.
      fields: the bodies' :class:`~jvortex.bodies.fields.BodyFields` at the step's poses.
      lam: the penalization parameter :math:`\lambda` (> 0).
      dt: the time step.
      inertia: with ``False`` the terms :math:`|S_i|\dot{\bar V}_i` and :math:`J_i\dot\Omega_i`
        are left out (repeated updates in one step add them once).

    Returns the vorticity correction :math:`\nabla\times(u_\lambda - u)`, the forces ``(n_bodies, d)``
    and torques (2-D: ``(n_bodies,)``; 3-D: ``(n_bodies, 3)``, zero for now) of the module docstring.
    """
    nd = grid.ndim
    curl = make_curl(grid)
    vol = grid.cell_volume
    sum_grid = tuple(range(-nd, 0))

    def penalize(u, fields: BodyFields, lam, dt, inertia=True):
        dtype = u.dtype
        chi, ubar = fields.chi.astype(dtype), fields.ubar.astype(dtype)
        ldt = (lam * dt).astype(dtype)
        csum = jnp.sum(chi, axis=0)
        cu = jnp.sum(chi[:, None] * ubar, axis=0)  # sum_j chi_j ubar_j, (d, *shape)
        den = 1 + ldt * csum
        u_lam = (u + ldt * cu) / den
        # u_lam - ubar_i written without cancellation (where u_lam rounds to ubar_i the difference is not lost)
        slip = ((u[None] - ubar) + ldt * (cu[None] - ubar * csum[None, None])) / den
        f = (lam.astype(dtype) * chi)[:, None] * slip  # force density on each body, (n, d, *shape)
        F = jnp.sum(f, axis=sum_grid) * vol
        area = jnp.sum(chi, axis=sum_grid) * vol
        r = jnp.moveaxis(fields.r.astype(dtype), -1, 1)  # (n, d, *shape)
        m = jnp.sum(chi[:, None] * r, axis=sum_grid) * vol  # first moments about X_i, (n, d)
        on = 1.0 if inertia else 0.0
        a = fields.acceleration.astype(dtype)
        if nd == 2:
            alpha = fields.angular_acceleration.astype(dtype)
            w = fields.poses.angular_velocity.astype(dtype)
            # d/dt of the interior momentum |S| V + Omega z x m, with dm/dt = Omega z x m
            zxm = jnp.stack([-m[:, 1], m[:, 0]], axis=-1)
            forces = F + on * (area[:, None] * a + alpha[:, None] * zxm - (w**2)[:, None] * m)
            J = jnp.sum(chi * (r[:, 0] ** 2 + r[:, 1] ** 2), axis=sum_grid) * vol
            M = jnp.sum(r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0], axis=sum_grid) * vol
            torques = M + on * (J * alpha + m[:, 0] * a[:, 1] - m[:, 1] * a[:, 0])
        else:
            forces = F + on * area[:, None] * a
            torques = jnp.zeros((chi.shape[0], 3), dtype)
        return curl(u_lam - u), forces, torques

    return penalize
