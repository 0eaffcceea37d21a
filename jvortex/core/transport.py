r"""Transport of the particles: Runge-Kutta schemes, stretching, diffusion.

Particles carry :math:`\omega` (2-D scalar, 3-D vector) and obey

.. math:: \frac{dx_p}{dt} = u(x_p, t), \qquad
          \frac{d\omega_p}{dt} = (\omega_p\cdot\nabla) u(x_p, t) \quad\text{(3-D only)}.

Every Runge-Kutta stage is time-consistent: the particles at the stage
positions are remeshed, the velocity of that vorticity is solved on the grid
and interpolated back to them (Koumoutsakos 1997; Cottet & Koumoutsakos 2000,
ch. 7). The first stage starts on the nodes, where no interpolation is needed.
Viscous diffusion is Strang-split around the transport, applied on the grid
(:func:`jvortex.core.operators.make_diffusion`).
"""

from __future__ import annotations

SCHEMES = {
    # name: (a matrix rows as tuples, b weights, c nodes)
    "euler": (((),), (1.0,), (0.0,)),
    "rk2": (((), (1.0,)), (0.5, 0.5), (0.0, 1.0)),  # Heun
    "rk4": (((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0)), (1 / 6, 1 / 3, 1 / 3, 1 / 6), (0.0, 0.5, 0.5, 1.0)),
}

__all__ = ["SCHEMES", "get_scheme", "rk_transport"]


def get_scheme(name: str):
    """The Butcher tableau ``(a, b, c)`` of an explicit Runge-Kutta scheme by name.

    ``euler`` (forward Euler), ``rk2`` (Heun: trapezoidal weights 1/2, 1/2) or ``rk4`` (the
    classical fourth-order scheme, weights 1/6, 1/3, 1/3, 1/6).

    Raises:
      ValueError: for another name.
    """
    if name not in SCHEMES:
        raise ValueError(f"scheme={name!r}: allowed values are {sorted(SCHEMES)}")
    return SCHEMES[name]


def rk_transport(rates, omega0, dt, scheme: str, first_rates):
    r"""Integrate particle positions and strengths over one step.

    With the tableau :math:`(a, b)` of ``scheme`` and stage rates
    :math:`k_i = \text{rates}(\Delta t\sum_{j<i} a_{ij}k^x_j,\ \omega_0 + \Delta t\sum_{j<i} a_{ij}k^q_j)`,
    the step ends at :math:`d = \Delta t\sum_i b_i k^x_i`, :math:`q = \omega_0 + \Delta t\sum_i b_i k^q_i`
    (particles start on the nodes; each stage's rates come from the remeshed particles, so the
    stages are time-consistent: Cottet & Koumoutsakos 2000, ch. 7).

    Args:
      rates: ``rates(disp, q) -> (dx/dt, dq/dt)`` for particles displaced by
        ``disp`` from their nodes carrying ``q`` (``dq/dt`` may be ``None``).
      omega0: strengths at the start (particles on the nodes).
      dt: time step.
      scheme: a name in :data:`SCHEMES`.
      first_rates: the rates of the first stage (particles on the nodes),
        computed by the caller on the grid.

    Returns:
      ``(disp, q)`` at the end of the step.
    """
    a, b, _c = get_scheme(scheme)
    ks = []
    for i, row in enumerate(a):
        if i == 0:
            k = first_rates
        else:
            disp = sum(aij * dt * kx for aij, (kx, _) in zip(row, ks) if aij != 0.0)
            q = omega0
            if ks[0][1] is not None:
                q = omega0 + sum(aij * dt * kq for aij, (_, kq) in zip(row, ks) if aij != 0.0)
            k = rates(disp, q)
        ks.append(k)
    disp = sum(bi * dt * kx for bi, (kx, _) in zip(b, ks))
    q = omega0
    if ks[0][1] is not None:
        q = omega0 + sum(bi * dt * kq for bi, (_, kq) in zip(b, ks))
    return disp, q
