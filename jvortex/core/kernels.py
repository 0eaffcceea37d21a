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
import functools
from fractions import Fraction as F

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["Kernel", "KERNELS", "get_kernel"]


@dataclasses.dataclass(frozen=True)
class Kernel:
    r"""A remeshing kernel: ``W(x)`` for ``x`` in grid units.

    Even, interpolating (:math:`W(0) = 1`, :math:`W(j) = 0` for integers :math:`j \ne 0`) and
    moment-preserving, :math:`\sum_j (x - j)^m W(x - j) = \delta_{m0}` for :math:`m \le` ``order``
    (M4': Monaghan 1985; :math:`\Lambda_{p,r}`: Cottet, Etancelin, Perignon & Picard 2014).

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
        """Evaluate ``W(x)`` elementwise (differentiable to any order in ``x``, see :meth:`derivative`)."""
        return _kernel_fn(tuple(map(tuple, self.pieces)), 0)(x)

    def derivative(self, x, order: int = 1):
        r"""Evaluate the ``order``-th derivative :math:`W^{(m)}(x)` elementwise.

        Inside a piece, :math:`W^{(m)}(x) = \operatorname{sign}(x)^m\, p_k^{(m)}(|x| - k)` for
        :math:`k < |x| < k + 1`, with the derivative coefficients computed exactly from
        :attr:`pieces`, and zero for :math:`|x| \ge` ``half_support`` (the support stays
        compact, as the remeshing stencils assume). At the interior knots (integer
        :math:`|x| <` ``half_support``, where particles sit before they move) the value is the
        mean of the two one-sided limits, i.e. the limit of central differences. Where
        :math:`W^{(m)}` is continuous (always for :math:`m \le r`, the kernel's smoothness: C0
        ``linear``, C1 ``m4p``, C2 ``lambda42``, C4 ``lambda64``) all of this is the exact
        derivative. Where it jumps it is a convention: the hat's :math:`W'` is
        :math:`-\operatorname{sign}(x)` inside and zero at :math:`x = 0, \pm 1` (so remeshing
        with the hat has a zero derivative with respect to a displacement of a particle that
        sits exactly on a node); ``m4p``'s :math:`W''` at :math:`x = \pm 1` is the mean of its
        two sides and zero at :math:`\pm 2`. (``jax`` autodiff through the ``jnp.where`` /
        ``jnp.abs`` form of the kernel would give the limit from :math:`x \to 0^+` at zero and
        from :math:`|x| \to k^+` at the other knots: for the hat :math:`W'(0) = -1`.)

        Differentiable to any order: the derivative of :math:`W^{(m)}` is
        :math:`W^{(m+1)}` (``jax.custom_jvp``), so ``jax.grad`` and ``jax.jvp`` of the kernel
        never trace through the polynomials' Horner schemes.

        Raises:
          ValueError: for a negative or non-integer ``order``.
        """
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 0:
            raise ValueError(f"order={order!r}: must be an integer >= 0")
        return _kernel_fn(tuple(map(tuple, self.pieces)), int(order))(x)


def _derivative_coeffs(coeffs, order):
    """Exact coefficients (Fractions) of the ``order``-th derivative of ``sum_i c_i t^i``."""
    from math import perm

    return [F(c) * perm(i, order) for i, c in enumerate(coeffs) if i >= order]


def _horner(coeffs, t):
    poly = jnp.zeros_like(t)
    for c in reversed(coeffs):  # Horner in the local coordinate
        poly = poly * t + c
    return poly


def _evaluate(pieces, order, x):
    """``W^(order)(x)``; see :meth:`Kernel.__call__` and :meth:`Kernel.derivative`."""
    a = jnp.abs(x)
    out = jnp.zeros_like(a)
    if order == 0:  # W is continuous: each piece on [k, k + 1)
        for k, coeffs in enumerate(pieces):
            out = jnp.where((a >= k) & (a < k + 1), _horner(coeffs, a - k), out)
        return out
    derivs = [_derivative_coeffs(c, order) for c in pieces]
    for k, dc in enumerate(derivs):
        if dc:
            out = jnp.where((a > k) & (a < k + 1), _horner([float(c) for c in dc], a - k), out)
    # interior knots |x| = k: the mean of the one-sided limits in |x| (the sign factor below makes x = 0 zero for
    # odd orders); at the support end |x| = half_support the value stays zero
    for k in range(len(pieces)):
        right = derivs[k][0] if derivs[k] else F(0)  # p_k^(m)(0)
        value = right if k == 0 else (sum(derivs[k - 1], F(0)) + right) / 2  # with p_{k-1}^(m)(1)
        out = jnp.where(a == k, float(value), out)
    if order % 2:
        out = out * jnp.sign(x).astype(out.dtype)
    return out


@functools.lru_cache(maxsize=None)
def _kernel_fn(pieces, order):
    """``x -> W^(order)(x)`` with the JVP rule ``d W^(m) = W^(m+1) dx``."""

    @jax.custom_jvp
    def fn(x):
        return _evaluate(pieces, order, x)

    @fn.defjvp
    def fn_jvp(primals, tangents):
        (x,), (dx,) = primals, tangents
        return fn(x), _kernel_fn(pieces, order + 1)(x) * dx

    return fn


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
    """Look a kernel up by name (or pass a :class:`Kernel` through).

    Names are those of :data:`KERNELS` (``linear``, ``m4p``, ``lambda42``, ``lambda64``) and the
    aliases ``hat``, ``m4'``/``lambda21`` and ``m6p``/``m6'``.

    Raises:
      ValueError: for an unknown name; the message lists the allowed ones.
    """
    if isinstance(kernel, Kernel):
        return kernel
    name = _ALIASES.get(str(kernel).lower(), str(kernel).lower())
    if name not in KERNELS:
        raise ValueError(f"kernel={kernel!r}: allowed values are {sorted(KERNELS)} (aliases {sorted(_ALIASES)})")
    return KERNELS[name]
