r"""Interpolation and remeshing kernels.

Each kernel :math:`W` is an even, compactly supported, piecewise polynomial in
:math:`|x|` (in units of the grid spacing), interpolating (:math:`W(0) = 1`,
:math:`W(j) = 0` for integers :math:`j \ne 0`) and preserving the discrete
moments

.. math::  \sum_j (x - j)^m \, W(x - j) = \delta_{m0}, \qquad m = 0, \dots, p,

for every :math:`x`, so that remeshing with it is of order :math:`p`.

=============  =================  =======  ===========  ==============
name           also known as      support  moments      smoothness
=============  =================  =======  ===========  ==============
``linear``     hat, :math:`\Lambda_1`  [-1, 1]  0-1          C0
``m4p``        M4', :math:`\Lambda_{2,1}`  [-2, 2]  0-2          C1
``lambda42``   M6', :math:`\Lambda_{4,2}`  [-3, 3]  0-4          C2
``lambda64``   :math:`\Lambda_{6,4}`   [-4, 4]  0-6          C4
=============  =================  =======  ===========  ==============

M4' is from Monaghan (1985); :math:`\Lambda_{p,r}` from Cottet, Etancelin,
Perignon & Picard (2014), "High order semi-Lagrangian particle methods for
transport equations: numerical analysis and implementation issues", ESAIM:
M2AN 48. The coefficients below are the unique piecewise polynomials of degree
:math:`2r + 1` with the support, smoothness, interpolation and moment
conditions above; ``tests/test_kernels.py`` re-derives them by solving those
linear conditions and checks the moments at random points.
"""

from __future__ import annotations

import dataclasses
from fractions import Fraction as F

import jax.numpy as jnp

__all__ = ["Kernel", "KERNELS", "get_kernel"]


@dataclasses.dataclass(frozen=True)
class Kernel:
    """A remeshing kernel: ``W(x)`` for ``x`` in grid units.

    Attributes:
      name: registry name.
      half_support: ``W(x) = 0`` for ``|x| >= half_support`` (an integer).
      order: moments ``0 .. order`` are preserved.
      pieces: polynomial coefficients on ``[k, k + 1)`` for
        ``k = 0 .. half_support - 1``, in increasing powers of the local
        coordinate ``|x| - k`` (better conditioned than powers of ``|x|``).
    """

    name: str
    half_support: int
    order: int
    pieces: tuple[tuple[float, ...], ...]

    @property
    def support(self) -> int:
        """Number of nodes a particle touches per axis."""
        return 2 * self.half_support

    def __call__(self, x):
        """Evaluate ``W(x)`` elementwise (differentiable in ``x``)."""
        a = jnp.abs(x)
        out = jnp.zeros_like(a)
        for k, coeffs in enumerate(self.pieces):
            t = a - k
            poly = jnp.zeros_like(a)
            for c in reversed(coeffs):  # Horner in the local coordinate
                poly = poly * t + c
            out = jnp.where((a >= k) & (a < k + 1), poly, out)
        return out


def _shift(coeffs, k):
    """Exact coefficients of ``p(t + k)`` in powers of ``t`` from those of ``p(a)``."""
    from math import comb

    coeffs = [F(c) for c in coeffs]
    return [sum(coeffs[i] * comb(i, j) * F(k) ** (i - j) for i in range(j, len(coeffs))) for j in range(len(coeffs))]


def _kernel(name, order, pieces):
    """Build a kernel from coefficients in powers of ``|x|`` (as published)."""
    local = tuple(tuple(float(c) for c in _shift(p, k)) for k, p in enumerate(pieces))
    return Kernel(name, len(pieces), order, local)


LINEAR = _kernel("linear", 1, [[1, -1]])

M4P = _kernel("m4p", 2, [[1, 0, F(-5, 2), F(3, 2)], [2, -4, F(5, 2), F(-1, 2)]])

LAMBDA42 = _kernel(
    "lambda42",
    4,
    [
        [1, 0, F(-5, 4), F(-35, 12), F(21, 4), F(-25, 12)],
        [-4, F(75, 4), F(-245, 8), F(545, 24), F(-63, 8), F(25, 24)],
        [18, F(-153, 4), F(255, 8), F(-313, 24), F(21, 8), F(-5, 24)],
    ],
)

LAMBDA64 = _kernel(
    "lambda64",
    6,
    [
        [1, 0, F(-49, 36), 0, F(7, 18), F(-3521, 144), F(12029, 144), F(-15617, 144), F(1015, 16), F(-1015, 72)],
        [F(-877, 5), F(72583, 60), F(-145467, 40), F(18809, 3), F(-54663, 8), F(390327, 80),
         F(-182549, 80), F(161777, 240), F(-1827, 16), F(203, 24)],
        [8695, F(-656131, 20), F(3938809, 72), F(-158725, 3), F(2354569, 72), F(-9644621, 720),
         F(523589, 144), F(-454097, 720), F(1015, 16), F(-203, 72)],
        [F(-142528, 5), F(375344, 5), F(-3942344, 45), F(178394, 3), F(-931315, 36), F(5385983, 720),
         F(-1035149, 720), F(127511, 720), F(-203, 16), F(29, 72)],
    ],
)

KERNELS: dict[str, Kernel] = {k.name: k for k in (LINEAR, M4P, LAMBDA42, LAMBDA64)}
_ALIASES = {"m4'": "m4p", "m6p": "lambda42", "m6'": "lambda42", "lambda21": "m4p", "hat": "linear"}


def get_kernel(kernel: str | Kernel) -> Kernel:
    """Look a kernel up by name (or pass a :class:`Kernel` through)."""
    if isinstance(kernel, Kernel):
        return kernel
    name = _ALIASES.get(str(kernel).lower(), str(kernel).lower())
    if name not in KERNELS:
        raise ValueError(f"kernel={kernel!r}: allowed values are {sorted(KERNELS)} (aliases {sorted(_ALIASES)})")
    return KERNELS[name]
