r"""Two-way coupling of free rigid bodies with the flow (Coquerelle & Cottet 2008).

The fluid and the bodies are one flow; the bodies are regions where the
velocity is made rigid by penalization (:mod:`jvortex.bodies.penalization`). A free
body's velocity is the **projection** of the flow velocity onto rigid motions
inside it (seed eq. 98; Coquerelle & Cottet 2008, J. Comput. Phys. 227,
9121-9137):

.. math::  \tilde V = \frac{\int w u\,dx}{\int w\,dx}, \qquad
           \tilde\Omega = \frac{\int w\,(x - X)\times u\,dx}{\int w\,|x - X|^2\,dx}

(:func:`project` solves the small system that also removes the grid's first
moment), with :math:`X` the body's centre (2-D; in 3-D only the translation
is projected for now). The weight is the body's share of the penalization,
:math:`w_i = \lambda\Delta t\chi_i/(1 + \lambda\Delta t\sum_j\chi_j)`: where
:math:`\lambda\Delta t\chi \gg 1` it is 1, so it is the seed's sharp
indicator of the solid, and the momentum the penalization then gives the
body's region is exactly :math:`\int w\,(V - u) = |S|(V - \tilde V)`. The
fluid's force on the body is therefore the penalization's momentum exchange,
the measure that the fixed-cylinder validations check. (Weighting with the
smooth mask :math:`\chi` instead leaves out the body's edge cells, where the
fluid lags most: a settling disc then falls 30 % too fast and its speed moves
with :math:`\Delta t`.)

**Density.** With :math:`\rho_s = \rho_f` the projection *is* the body's new
velocity. For :math:`\rho_s \ne \rho_f` the seed adds the baroclinic term
:math:`-\nabla p\times\nabla(1/\rho)` to the vorticity equation. We use an
equivalent for rigid bodies: the constant-density step accelerates the body
region as if it held fluid, so the fluid's force on the body over one step is
:math:`\rho_f|S|(\tilde V - V^{n-1})/\Delta t`; the same force acts on the
real body, which also feels gravity less buoyancy and the collision forces:

.. math::  \rho_s|S|\,(V^n - V^{n-1}) = \rho_f|S|\,(\tilde V - V^{n-1})
           + (\rho_s - \rho_f)|S|\,g\,\Delta t + F_\mathrm{col}\Delta t,

and likewise :math:`J_s(\Omega^n - \Omega^{n-1}) = J_f(\tilde\Omega - \Omega^{n-1})
+ T_\mathrm{col}\Delta t` with :math:`J_f/J_s = \rho_f/\rho_s`. It reduces to
the projection for :math:`\rho_s = \rho_f`. The pressure that the
penalization's correction of the body region raises in the fluid enters
:math:`\tilde V` at the next step, which is how the added mass appears: for a
disc released from rest the scheme accelerates it at
:math:`(\rho_s - \rho_f)g/(\rho_s + \rho_f)` (added-mass coefficient 1; measured
8-12 % below that at R/h = 8 and 4-6 % at R/h = 16, see the README), and
the two-level recursion is stable for :math:`\rho_s/\rho_f > 1/3` in a
lumped model where one update restores half the slip (its error factor is
:math:`(1 - \rho_f/\rho_s)/2` per step); a rising disc of density 0.5 is tested. This reasoning assumes one
penalization update per step; the step refuses more with free bodies.

**Precision.** The projection's moments are elementwise products summed over the grid (no matrix
unit, so full float32 on GPUs); the 3x3 system is solved by ``jnp.linalg.solve``.

**Mass and inertia** come from the level set: :math:`|S| = \int H_\varepsilon(\phi)`
(the centred Heaviside, whose integral is the body's area to
:math:`O(\varepsilon^2)`), :math:`m = \rho_s|S|` and
:math:`J = \rho_s\int H_\varepsilon(\phi)|x - X|^2`.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["project", "mass_properties", "update_velocity"]


def project(u, chi, r, vol):
    r"""The rigid motion nearest to ``u`` inside the mask ``chi`` (seed eq. 98).

    Args:
      u: velocity ``(d, *shape)``.
      chi: mask ``(*shape)``.
      r: the nodes' displacement from the body's centre :math:`X`, ``(*shape, d)``
        (:func:`jvortex.bodies.motions.displacement`).
      vol: the cell volume.

    Returns ``(V, Omega)``, the minimiser of
    :math:`\int\chi|u - V - \Omega\hat z\times(x - X)|^2`. With the first
    moment :math:`s = \int\chi(x - X)` it solves

    .. math::  |S|V + \Omega\,\hat z\times s = \int\chi u, \qquad
               (\hat z\times s)\cdot V + J\Omega = \int\chi(x - X)\times u,

    which is eq. 98 when :math:`X` is the mask's centroid (:math:`s = 0`); on
    a grid :math:`s` is small but not zero. 3-D: the mean velocity, and zero rotation.
    """
    d = u.shape[0]
    axes = tuple(range(1, u.ndim))
    m0 = jnp.sum(chi) * vol
    P = jnp.sum(chi * u, axis=axes) * vol
    if d != 2:
        return P / m0, jnp.zeros(3, u.dtype)
    r0, r1 = r[..., 0], r[..., 1]
    s0, s1 = jnp.sum(chi * r0) * vol, jnp.sum(chi * r1) * vol
    J = jnp.sum(chi * (r0**2 + r1**2)) * vol
    L = jnp.sum(chi * (r0 * u[1] - r1 * u[0])) * vol
    A = jnp.stack([jnp.stack([m0, 0 * m0, -s1]), jnp.stack([0 * m0, m0, s0]), jnp.stack([-s1, s0, J])])
    sol = jnp.linalg.solve(A, jnp.stack([P[0], P[1], L]))
    return sol[:2], sol[2]


def mass_properties(H, r, vol):
    r"""``(area, polar moment)``: :math:`\int H` and :math:`\int H|x - X|^2` of the indicator ``H``
    (``r`` the displacement :math:`x - X`, ``(*shape, d)``).

    Multiply by the density for the mass and the moment of inertia.
    """
    area = jnp.sum(H) * vol
    r2 = sum(r[..., k] ** 2 for k in range(r.shape[-1]))
    return area, jnp.sum(H * r2) * vol


def update_velocity(V, Omega, V_proj, Omega_proj, density, gravity, dt, accel=None, ang_accel=None):
    r"""The body's new velocity from the projection, gravity and collisions (module docstring).

    :math:`V^n = V^{n-1} + \mu(\tilde V - V^{n-1}) + (1 - \mu)g\Delta t + a_\mathrm{col}\Delta t`
    with :math:`\mu = \rho_f/\rho_s`, and the same for :math:`\Omega` without
    gravity. ``accel`` and ``ang_accel`` are the collision accelerations
    :math:`F_\mathrm{col}/m` and :math:`T_\mathrm{col}/J`.
    """
    mu = 1.0 / density
    V_new = V + mu * (V_proj - V) + (1 - mu) * gravity * dt
    Omega_new = Omega + mu * (Omega_proj - Omega)
    if accel is not None:
        V_new = V_new + accel * dt
    if ang_accel is not None:
        Omega_new = Omega_new + ang_accel * dt
    return V_new, Omega_new
