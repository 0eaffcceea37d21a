r"""A cylinder oscillating in line in fluid at rest (Keulegan-Carpenter flow).

The body moves as :math:`x(t) = A\sin(2\pi f t)` with :math:`U_\max = 2\pi f A`;
the defaults are Re = U_max D/ν = 100 and KC = U_max/(fD) = 5, the case of
Dütsch, Durst, Becker & Lienhart (1998, J. Fluid Mech. 360, 249-271). The
in-line force is fitted by least squares to Morison's equation over the last
periods,

.. math::  F_x = -\tfrac12\rho D C_d |U|U - \rho\frac{\pi D^2}{4} C_a \dot U,

where :math:`U` is the body velocity and :math:`C_a` the added-mass
coefficient (potential flow: 1). The force includes the inertia of the
body's own volume (:mod:`jvortex.penalization`), removed here so that
:math:`C_a` is the fluid's. This case has no pass/fail validation yet: we have
not confirmed published coefficients from their source, so ``jvortex run``
reports the fit and draws it.
"""

from __future__ import annotations

import numpy as np

from . import cylinder
from .base import Case

DEFAULTS = dict(cylinder.DEFAULTS, re=100.0, resolution=32, x0=-5.0, x1=5.0, y0=-3.0, y1=3.0, t_end=20.0,
                amplitude=5 / (2 * np.pi), frequency=0.2, direction="inline", damping=8, n_saves=20)


def setup(p):
    return cylinder.setup(p, u_inf=(0.0, 0.0))


def morison_fit(t, force, amplitude, frequency, t_min):
    """``(C_d, C_a)`` of the fit described in the module docstring (body frame: fluid at rest, D = 1, rho = 1)."""
    t = np.asarray(t)
    w = 2 * np.pi * frequency
    U = amplitude * w * np.cos(w * t)
    dU = -amplitude * w**2 * np.sin(w * t)
    keep = t >= t_min
    fluid = np.asarray(force)[keep] - (np.pi / 4) * dU[keep]  # remove the body-volume inertia
    A = np.stack([-0.5 * np.abs(U[keep]) * U[keep], -(np.pi / 4) * dU[keep]], axis=1)
    (cd, ca), *_ = np.linalg.lstsq(A, fluid, rcond=None)
    return float(cd), float(ca)


CASE = Case(
    name="oscillating-cylinder",
    description="cylinder oscillating in line in fluid at rest (Re 100, KC 5); Morison fit of the force",
    defaults=DEFAULTS,
    setup=setup,
)
