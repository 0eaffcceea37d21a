r"""A cylinder oscillating in line in fluid at rest (Keulegan-Carpenter flow).

The body moves as :math:`x(t) = A\sin(2\pi f t)` with :math:`U_\max = 2\pi f A`;
the defaults are Re = U_max D/ν = 100 and KC = U_max/(fD) = 5, the case of
Dütsch, Durst, Becker & Lienhart (1998, J. Fluid Mech. 360, 249-271). The
in-line force is fitted by least squares to Morison's equation over the last
periods,

.. math::  F_x = -\tfrac12\rho D C_d |U|U - \rho\frac{\pi D^2}{4} C_a \dot U,

where :math:`U` is the body velocity and :math:`C_a` the added-mass
coefficient (potential flow: 1). The solver's force is already the fluid's
force on the body (the interior's inertia is accounted for in
:mod:`jvortex.bodies.penalization`). This case has no pass/fail validation yet: we
have not confirmed published coefficients from their source; ``jvortex run``
draws the force history and :func:`morison_fit` fits it.
"""

from __future__ import annotations

import numpy as np

from jvortex.app.cases import cylinder
from jvortex.app.cases.base import Case

DEFAULTS = dict(cylinder.DEFAULTS, re=100.0, resolution=32, x0=-5.0, x1=5.0, y0=-3.0, y1=3.0, t_end=20.0,
                amplitude=5 / (2 * np.pi), frequency=0.2, direction="inline", damping=8, n_saves=20)


def setup(p):
    r"""The cylinder oscillating as :math:`X(t) = A\sin(2\pi f t)\,\hat e` (``direction``: in line by
    default) in fluid at rest (:func:`jvortex.app.cases.cylinder.setup` with :math:`U_\infty = 0`).
    """
    return cylinder.setup(p, u_inf=(0.0, 0.0))


def morison_fit(t, force, amplitude, frequency, t_min):
    """``(C_d, C_a)`` of the fit described in the module docstring (fluid at rest, D = 1, rho = 1).

    ``t`` are the force times (``history["t"] - dt``: the force of a step is taken at its start).
    """
    t = np.asarray(t)
    w = 2 * np.pi * frequency
    U = amplitude * w * np.cos(w * t)
    dU = -amplitude * w**2 * np.sin(w * t)
    keep = t >= t_min
    A = np.stack([-0.5 * np.abs(U[keep]) * U[keep], -(np.pi / 4) * dU[keep]], axis=1)
    (cd, ca), *_ = np.linalg.lstsq(A, np.asarray(force)[keep], rcond=None)
    return float(cd), float(ca)


CASE = Case(
    name="oscillating-cylinder",
    description="cylinder oscillating in line in fluid at rest (Re 100, KC 5); Morison fit of the force",
    defaults=DEFAULTS,
    setup=setup,
)
