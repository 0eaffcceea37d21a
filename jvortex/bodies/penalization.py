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

from jvortex.bodies.motions import acceleration, displacement, level_set, pose, rigid_velocity, velocity
from jvortex.core.grid import Grid
from jvortex.bodies.levelset import heaviside
from jvortex.core.operators import make_curl

__all__ = ["make_penalization", "penalized_velocity", "grid_period"]


def grid_period(grid: Grid):
    """Per axis, the box length of a periodic axis or ``None``: bodies see their nearest periodic image."""
    if not any(grid.periodic):
        return None
    return tuple(float(L) if p else None for L, p in zip(grid.length, grid.periodic))


def penalized_velocity(u, chis, ubars, lam_dt):
    r""":math:`u_\lambda = (u + \lambda\Delta t\sum_i\chi_i\bar u_i)/(1 + \lambda\Delta t\sum_i\chi_i)`.

    ``chis`` are the masks ``(*shape)`` and ``ubars`` the rigid velocity
    fields ``(d, *shape)`` of the bodies. Where one mask is 1,
    :math:`|u_\lambda - \bar u| = |u - \bar u|/(1 + \lambda\Delta t)`.
    """
    den = 1 + lam_dt * sum(chis)
    return (u + lam_dt * sum(c * ub for c, ub in zip(chis, ubars))) / den


def make_penalization(grid: Grid, smoothing: float = 1.5, shift: float = 1.0):
    r"""Return ``penalize(u, bodies, t, lam, dt) -> (d_omega, forces, torques)``.

    One implicit Brinkman update (Angot, Bruneau & Fabrie 1999; in vorticity form Coquerelle &
    Cottet 2008) with the masks :math:`\chi_i = H_\varepsilon(\phi_i - s\varepsilon)` (``shift`` = s):
    :math:`d\omega = \nabla\times(u_\lambda - u)` with :math:`u_\lambda` of
    :func:`penalized_velocity`, and each body's momentum-exchange force
    :math:`F_i = \int\lambda\chi_i(u_\lambda - \bar u_i)\,dx + \frac{d}{dt}\int\chi_i\bar u_i\,dx`
    and torque (module docstring).

    Args (of the closure):
      u: the flow velocity ``(d, *grid.shape)`` including :math:`U_\infty`.
      bodies: a tuple of :class:`~jvortex.bodies.motions.Body`.
      t: the time at which the bodies' poses are taken.
      lam: the penalization parameter :math:`\lambda` (> 0).
      dt: the time step.

    With ``inertia=False`` the terms :math:`|S_i|\dot{\bar V}_i` and
    :math:`J_i\dot\Omega_i` are left out (repeated updates in one step add
    them once). ``phis``: the bodies' level sets on the grid at ``t``, when
    the caller has them already (the free-body update does). Returns the
    vorticity correction :math:`\nabla\times(u_\lambda - u)`, the forces ``(n_bodies, d)`` and
    torques (2-D: ``(n_bodies,)``) of the module docstring. ``smoothing`` is
    :math:`\varepsilon/h`, the half-width of the smoothed Heaviside in grid spacings.
    """
    nd = grid.ndim
    curl = make_curl(grid)
    eps = smoothing * grid.h
    vol = grid.cell_volume
    mesh = grid.mesh()
    period = grid_period(grid)

    def penalize(u, bodies, t, lam, dt, inertia=True, phis=None):
        dtype = u.dtype
        x = jnp.stack([jnp.asarray(m, dtype) for m in mesh], axis=-1)
        if phis is None:
            phis = [level_set(b, x, t, period) for b in bodies]
        chis = [heaviside(phi - shift * eps, eps).astype(dtype) for phi in phis]
        ubars = [rigid_velocity(b, x, t, period).astype(dtype) for b in bodies]
        ldt = (lam * dt).astype(dtype)
        u_lam = penalized_velocity(u, chis, ubars, ldt)
        den = 1 + ldt * sum(chis)
        forces, torques = [], []
        on = 1.0 if inertia else 0.0
        for b, c, ub in zip(bodies, chis, ubars):
            # u_lam - ub written without cancellation (where u_lam rounds to ub, the difference is not lost)
            slip = ((u - ub) + ldt * sum(cj * (uj - ub) for cj, uj in zip(chis, ubars))) / den
            f = (lam.astype(dtype) * c) * slip  # force density on the body, (d, *shape)
            X, _ = pose(b, t)
            _, w = velocity(b, t)
            a, alpha = acceleration(b, t)
            a, alpha, w = a.astype(dtype), jnp.asarray(alpha, dtype), jnp.asarray(w, dtype)
            area = jnp.sum(c) * vol
            rx = displacement(x, X, period)
            r = [rx[..., k] for k in range(nd)]
            m = jnp.stack([jnp.sum(c * rk) for rk in r]) * vol  # first moment about X
            F = jnp.sum(f, axis=tuple(range(1, nd + 1))) * vol
            if nd == 2:
                # d/dt of the interior momentum |S| V + Omega z x m, with dm/dt = Omega z x m
                zxm = jnp.stack([-m[1], m[0]])
                forces.append(F + on * (area * a + alpha * zxm - w**2 * m))
                J = jnp.sum(c * (r[0] ** 2 + r[1] ** 2)) * vol
                M = jnp.sum(r[0] * f[1] - r[1] * f[0]) * vol
                torques.append(M + on * (J * alpha + m[0] * a[1] - m[1] * a[0]))
            else:
                forces.append(F + on * area * a)
        d_omega = curl(u_lam - u)
        n = len(bodies)
        forces = jnp.stack(forces) if n else jnp.zeros((0, nd), dtype)
        torques = jnp.stack(torques) if (n and nd == 2) else jnp.zeros((n,) if nd == 2 else (n, 3), dtype)
        return d_omega, forces, torques

    return penalize
