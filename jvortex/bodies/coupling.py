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
:math:`\tilde V` at the next step, which is how the added mass appears. The
rigid region (where :math:`\lambda\Delta t\chi \gg 1`, area :math:`|S_w| = \int w`) can differ
from the body's area :math:`|S| = \int H_\varepsilon(\phi)` by a layer of nodes: the update then uses
:math:`\mu = q/(\rho_s/\rho_f - 1 + q)`, :math:`q = |S_w|/|S|`, which conserves
:math:`\int u + \sum(\rho_i - 1)|S_i|V_i` exactly (:func:`update_velocity`).

**Where the added mass comes from, and its error.** One update restores the fraction :math:`f` of a
rigid slip inside the body (the solenoidal part of a uniform field in a disc is half of it inside: the
curl-only correction is the Helmholtz projection); the rest stays in transit and is read by the next
projection. A lumped model of the recursion accelerates a body released from rest at
:math:`(\rho_s - \rho_f)g/(\rho_s + \rho_f C)` with :math:`C = (1 - f)/f`: :math:`C = 1` for
:math:`f = 1/2`, and in general :math:`f = 1/(1 + C)` with :math:`C` the shape's added-mass coefficient,
so the scheme carries the added mass of any shape without computing it. On the grid the update is
:math:`A = WP_hW` (:math:`W` the rigid region's nodes, :math:`P_h` the discrete curl followed by the
velocity solve), and after :math:`K` updates the added mass is
:math:`C_K = \langle e, \sum_{k<K}(I - A)^k e\rangle/|S_w| - 1 \to \langle e, A^{-1}e\rangle/|S_w| - 1`
for the rigid slip :math:`e`. In the continuum :math:`e` is an eigenvector of :math:`A` (eigenvalue
1/2, :math:`C_K = 1 - 2^{1-K}`). On the grid it is not: the smeared edge of the correction's vortex
sheet and the staircase of the node set put part of :math:`e` on slowly corrected modes, and since
:math:`\langle A^{-1}\rangle \ge 1/\langle A\rangle` the added mass is too large and grows with the
number of updates, not with time (which is why the error was the same at any :math:`\Delta t`, with
every kernel and at any :math:`\nu`). Iterated updates without transport give :math:`C_{50}` = 1.50,
1.22, 1.20 at R/h = 8 for smoothing radii :math:`\varepsilon` = 2h, h, h/2 of the unbounded solver
(order 6), and 1.08 for the exact spectral projection of the node set (periodic, spectral curl); 1.24,
1.10, 1.09, 1.03 at R/h = 16: the discrete body drags along the fluid within about
:math:`\varepsilon/2` of its edge plus 0.15 h trapped in the staircase's notches. A released disc then
accelerates 14.9 % (:math:`\varepsilon = 2h`) and 6.5 % (:math:`\varepsilon = h`) too slowly at
:math:`\rho_s/\rho_f` = 1.01, R/h = 8, off the lattice, and 2.6 % at R/h = 16 (first order in h;
``tests/bodies/test_coupling.py``): the free-body cases use :math:`\varepsilon = h`. Two penalization
updates per step do not help (the error follows the number of updates).

**Why the goal of 3 % at R/h = 8 is out of reach of a node-based rigid region.** Measured on the released
disc (:math:`\rho_s/\rho_f` = 1.01; R/h = 8 / 16):

* any exact discrete projection of the node set (spectral, 2nd- or 4th-order collocated, or the
  staggered-equivalent pair whose 5-point Laplacian makes it exact on the lattice; periodic box, against
  the converged value): -3.8 / -1.7 % (-0.6 % at R/h = 32). This is the node set's floor: the fluid in the
  staircase's notches moves with the body, so its inertial envelope lies about 0.2 h outside its area;
* a 6th-order curl and :math:`\varepsilon = h/2`: -4.9 / -1.3 %;
* the rigid region retracted by 0.2 h (:math:`\phi > 0.2h`, as immersed-boundary codes retract their
  markers, Breugem 2012): -2.2 / +0.2 % (-1.8 / +0.2 % at 1.5, -0.4 / +0.1 % at 10), which meets it, but the
  viscous no-slip surface moves in with it: the Stokes drag of the ``stokes-array`` case at
  :math:`\phi` = 0.05, a/h = 16 goes from -1.7 % to -3.2 % (its tolerance is 2 %);
* a smooth share, the reset :math:`u \leftarrow (1 - \chi)u + \chi\bar u` with :math:`\chi` a Heaviside of
  width h centred 0.5 h inside: -3.6 / -0.9 %, and the body's response no longer depends on where it sits on
  the lattice (within 0.2 %; the sharp region gives -2.3 to -6.8 % at R/h = 8 as the disc's centre moves
  over a cell), but the same Stokes drag falls to -2.9 %
  (a partly reset node is a porous layer for the viscous flow and counts whole in the inertia: its fluid
  lags by :math:`(1 - w)/w` of a step's change and carries it).

The inertia sees the cells of the rigid region, the viscous no-slip its outermost nodes (0.18 h inside the
surface once the splitting slip is corrected, at every :math:`\nu\Delta t/h^2` from 0.1 to 1.6): on a
node-based rigid region the two are about 0.4 h apart and no shift of the region meets both the added-mass
goal and the low-Re drags. That needs an edge whose cut cells keep their fluid part moving with the fluid
(a cut-cell or ghost-fluid reset), a different treatment of the boundary.

The two-level recursion is stable for :math:`\rho_s/\rho_f > 1/3` in the lumped model where one
update restores half the slip (its error factor is :math:`(1 - \rho_f/\rho_s)/2` per step); a rising
disc of density 0.5 is tested. This reasoning assumes one penalization update per step; the step
refuses more with free bodies.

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


def update_velocity(V, Omega, V_proj, Omega_proj, density, gravity, dt, accel=None, ang_accel=None,
                    area_ratio=1.0, inertia_ratio=1.0):
    r"""The body's new velocity from the projection, gravity and collisions (module docstring).

    :math:`V^n = V^{n-1} + \mu(\tilde V - V^{n-1}) + (1 - \mu)g\Delta t + a_\mathrm{col}\Delta t`
    with :math:`\mu = q/(\rho_s/\rho_f - 1 + q)`, and the same for :math:`\Omega` without
    gravity (with :math:`q_J` for :math:`q`). ``accel`` and ``ang_accel`` are the collision accelerations
    :math:`F_\mathrm{col}/m` and :math:`T_\mathrm{col}/J`.

    ``area_ratio`` :math:`q = |S_w|/|S|` is the area of the projection weight (the region the
    penalization makes rigid, :math:`\int w`) over the body's own area :math:`|S| = \int H_\varepsilon(\phi)`,
    and ``inertia_ratio`` :math:`q_J` the same for the polar moments. The rigid region holds the
    body and, where it is larger, a layer of fluid moving with it: its momentum balance is
    :math:`((\rho_s - \rho_f)|S| + \rho_f|S_w|)(V^n - V^{n-1}) = \rho_f|S_w|(\tilde V - V^{n-1}) +
    (\rho_s - \rho_f)|S|g\Delta t`, which conserves :math:`\int u + \sum_i(\rho_i - 1)|S_i|V_i` exactly
    for any :math:`|S_w|` (the penalization gives the fluid :math:`|S_w|(V^n - \tilde V)`). With
    :math:`q = 1`, :math:`\mu = \rho_f/\rho_s`.
    """
    q = jnp.asarray(area_ratio)
    qJ = jnp.asarray(inertia_ratio)
    mu = q / (density - 1.0 + q)
    mu_J = qJ / (density - 1.0 + qJ)
    V_new = V + mu * (V_proj - V) + (1 - mu) * gravity * dt
    Omega_new = Omega + mu_J * (Omega_proj - Omega)
    if accel is not None:
        V_new = V_new + accel * dt
    if ang_accel is not None:
        Omega_new = Omega_new + ang_accel * dt
    return V_new, Omega_new
