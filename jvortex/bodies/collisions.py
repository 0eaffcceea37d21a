r"""Short-range repulsive collisions: the 1-D model of Coquerelle & Cottet (2008).

The one-dimensional model (section 2.2.1 of the reference)
------------------------------------------------------------
A material point at distance :math:`x(t) > 0` from a wall at :math:`x = 0`
obeys the dynamical system

.. math::
    \ddot x = \frac{\kappa}{x}\, e^{-x/\varepsilon}                 \qquad (20)

(:func:`repulsion`): short range (it acts over a width of order
:math:`\varepsilon` around the wall) and singular at contact, so the point
never reaches the wall. :math:`\kappa \ge 0` has the dimension of a velocity
squared and :math:`\varepsilon > 0` is a length.

Energy
    The force derives from the potential (zero at infinity; the paper's
    :math:`E(x)`, "up to an additive constant")

    .. math::
        U(x) = \int_x^\infty \frac{\kappa}{s} e^{-s/\varepsilon}\,ds
             = \kappa\,E_1(x/\varepsilon), \qquad
        E_1(z) = \int_z^\infty \frac{e^{-y}}{y}\,dy,

    (:func:`potential`, :func:`exp1`): :math:`\ddot x = -U'(x)`, and the
    Hamiltonian :math:`H = v^2/2 + \kappa E_1(x/\varepsilon)`
    (:func:`energy`) is conserved. The collision is therefore elastic: the
    point leaves with the speed it arrived with.

Turning point (eq. 21)
    A point starting at :math:`x_0` with :math:`v_0 < 0` stops (:math:`v = 0`)
    at the :math:`x^*` given by energy conservation,

    .. math::
        E_1(x^*/\varepsilon) = \frac{v_0^2}{2\kappa} + E_1(x_0/\varepsilon),
        \qquad
        x^* \simeq \varepsilon\,E_1^{-1}\!\Big(\frac{v_0^2}{2\kappa}\Big)
        \quad (x_0 \gg \varepsilon)                                 \qquad (21)

    (:func:`turning_point`, :func:`exp1_inverse`; the paper writes
    :math:`G_\varepsilon` and :math:`G` for the inverses of
    :math:`F_\varepsilon(x) = \int_x^{1/\varepsilon} e^{-y}/y\,dy` and of
    :math:`F = E_1`, with :math:`x_0 = 1`).

Rebound scaling
    With :math:`\kappa = c\,v_0^2` (:func:`stiffness`, as the paper advises:
    :math:`\kappa` proportional to the square of the approach velocity), eq.
    21 gives :math:`x^*/\varepsilon = E_1^{-1}(1/(2c))`, independent of
    :math:`v_0`: the rebound distance is proportional to :math:`\varepsilon`.
    :func:`coefficient_for_rebound` returns the :math:`c` that puts the
    turning point at a prescribed :math:`x^*/\varepsilon`
    (:math:`c = 1/(2E_1(x^*/\varepsilon))`), :func:`rebound_ratio` the
    converse. Without this scaling (fixed :math:`\kappa`) a fast point comes
    closer: :math:`x^*` decreases as :math:`v_0^2/\kappa` grows.

Time integration
    :func:`simulate_1d` integrates eq. 20 with velocity Verlet (``order=2``)
    or its 4th-order symmetric triple-jump composition (``order=4``, the
    default; Forest & Ruth 1990, Yoshida 1990). Both are symplectic and time
    reversible, so the energy error stays bounded (no drift) and is
    :math:`O((\Delta t/\tau)^p)` with :math:`\tau = \varepsilon/|v_0|` the
    collision time. Measured on :math:`x_0 = 1`, :math:`v_0 = -1`,
    :math:`\varepsilon = 0.05`, :math:`x^* = 0.75\varepsilon` in float64:
    the maximum relative energy error over the rebound is
    :math:`5\cdot10^{-6}`, :math:`6\cdot10^{-8}`, :math:`5\cdot10^{-10}` at
    :math:`\Delta t = \tau/10, \tau/30, \tau/100` with order 4, and
    :math:`7\cdot10^{-4}`, :math:`7\cdot10^{-6}`, :math:`7\cdot10^{-8}` at
    :math:`\tau/10, \tau/100, \tau/1000` with order 2 (per unit of time the
    4th-order scheme costs three force evaluations, Verlet one). The step
    must resolve :math:`\tau`: a step that jumps over the wall
    (:math:`x \le 0`) is not detected and yields garbage.

The level-set (distributed) model (section 2.2.2, eq. 22)
---------------------------------------------------------
For bodies :math:`S_i` with level sets :math:`\phi_i` (in jvortex
:math:`\phi > 0` inside, see :mod:`jvortex.bodies.levelset`), the paper applies
"point forces similar to the right hand side of (20)" on the points of the
interface of :math:`S_i`, localised by a 1-D cut-off function of
:math:`\phi_i`; the distance of those points to :math:`S_j` and the direction
of the force are read from :math:`\phi_j`, and the forces of all pairs are
summed with coefficients :math:`\kappa_{ij}` proportional to the square of the
relative velocity of the pair just before the collision. In jvortex terms: at
a point :math:`x` of :math:`\Gamma_i` outside :math:`S_j`, the distance is
:math:`d_j = -\phi_j(x) > 0`, the force density is
``repulsion(d_j, kappa_ij, eps)`` along the outward normal of :math:`S_j`,
:math:`-\nabla\phi_j/|\nabla\phi_j|`, and it is spread over
:math:`\Gamma_i` by a surface delta of :math:`\phi_i`. (The signs and the
exact form of eq. 22 are hard to read in the seed's text extraction; the
section "Level-set collision forces" at the end of this module is reserved for
that function.)

Conventions
-----------
* Everything is pure ``jax.numpy``: ``jit``/``vmap``/``grad`` friendly, in
  float32 or float64 (the dtype of the inputs; Python scalars follow JAX's
  default float). Arguments broadcast against each other.
* :func:`exp1` and :func:`exp1_inverse` are evaluated at a fixed cost (no
  data-dependent loops, unlike ``jax.scipy.special.exp1``, whose while loops
  can fail to terminate on arrays mixing tiny and large arguments) and carry
  exact derivative rules (``jax.custom_jvp``); float64 accuracy is a few
  :math:`10^{-15}` relative (float32: a few :math:`10^{-6}`).
* Parameters are checked when concrete (``ValueError`` naming the argument, its
  value and what is allowed): ``eps > 0``, ``kappa >= 0``, ``x0 > 0``,
  ``dt > 0``, ``n_steps >= 1``; values that are JAX tracers (inside
  ``jit``/``grad``/``vmap``) are not checked. Distances ``x`` passed to
  :func:`repulsion`, :func:`potential` and :func:`energy` are not checked (they
  may be fields): the model needs :math:`x > 0`.

References
----------
* M. Coquerelle and G.-H. Cottet, "A vortex level set method for the two-way
  coupling of an incompressible fluid with colliding rigid bodies",
  J. Comput. Phys. 227 (2008) 9121-9137, section 2.2 (eqs. 20-22).
* M. Abramowitz and I. A. Stegun, *Handbook of Mathematical Functions*, 1964,
  5.1.11 (the series of :math:`E_1`), 5.1.22 (its continued fraction),
  5.1.20 (the bounds :math:`\tfrac12 e^{-z}\ln(1+2/z) < E_1(z) <
  e^{-z}\ln(1+1/z)`).
* E. Forest and R. D. Ruth, "Fourth-order symplectic integration",
  Physica D 43 (1990) 105-117; H. Yoshida, "Construction of higher order
  symplectic integrators", Phys. Lett. A 150 (1990) 262-268.
* E. Hairer, C. Lubich and G. Wanner, *Geometric Numerical Integration*,
  Springer, 2006 (bounded energy error of symplectic schemes).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "DEFAULT_REBOUND",
    "DEFAULT_STIFFNESS",
    "LEVEL_SET_STIFFNESS",
    "level_set_collisions",
    "ORDERS",
    "Trajectory1D",
    "exp1",
    "exp1_inverse",
    "repulsion",
    "potential",
    "energy",
    "turning_point",
    "coefficient_for_rebound",
    "rebound_ratio",
    "stiffness",
    "simulate_1d",
]

#: Orders of accuracy of :func:`simulate_1d` (velocity Verlet, triple jump).
ORDERS = (2, 4)

#: Default rebound distance :math:`x^*/\varepsilon` of :func:`stiffness`: the
#: point turns one range :math:`\varepsilon` away from the wall.
DEFAULT_REBOUND = 1.0

#: Default coefficient :math:`c` of :math:`\kappa = c\,v^2` (:func:`stiffness`):
#: ``coefficient_for_rebound(DEFAULT_REBOUND)`` :math:`= 1/(2E_1(1)) \approx 2.2791`
#: (computed here in plain Python, from the series of :math:`E_1`).
DEFAULT_STIFFNESS = 0.5 / (-0.57721566490153286061
                           + sum((-1.0) ** (k + 1) / (k * math.factorial(k)) for k in range(1, 30)))

# Series for z <= _SPLIT, continued fraction beyond: with these depths both
# truncation errors are about 2e-16 relative at the split (rounding in the
# series' cancellation brings the total to at most 6e-15 there; vs mpmath).
_SPLIT = 2.0
_SERIES_TERMS = 26
_FRACTION_DEPTH = 60
# Newton steps of exp1_inverse (quadratic, monotone from the first iterate;
# 6 suffice in float64 from y = 1e-300 to 1e300).
_NEWTON_STEPS = 10
# Coefficients (-1)^(k+1) / (k k!) of the series E1(z) = -gamma - ln z + sum_k c_k z^k.
_SERIES = tuple((-1.0) ** (k + 1) / (k * math.factorial(k)) for k in range(1, _SERIES_TERMS + 1))


# ----------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------


def _is_tracer(v) -> bool:
    return isinstance(v, jax.core.Tracer)


def _concrete(*values) -> bool:
    """True when no value is a JAX tracer (so that it can be checked in numpy)."""
    return not any(_is_tracer(v) for v in jax.tree_util.tree_leaves(values))


def _fmt(v) -> str:
    """A short representation of a (possibly array) value for error messages."""
    arr = np.asarray(v)
    if arr.ndim == 0:
        return repr(arr.item())
    if arr.size <= 12:
        return repr(arr.tolist())
    return f"<array shape={arr.shape} min={arr.min():.6g} max={arr.max():.6g}>"


def _check_real(name, v):
    if not _concrete(v):
        return None
    try:
        arr = np.asarray(v)
    except Exception:
        arr = None
    if arr is None or arr.dtype.kind not in "biuf" or arr.size == 0:
        raise ValueError(f"{name}={v!r}: must be a real number or a non-empty array of real numbers")
    return arr.astype(float)


def _check_positive(name, v):
    arr = _check_real(name, v)
    if arr is not None and not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
        raise ValueError(f"{name}={_fmt(v)}: must be finite and > 0")


def _check_nonnegative(name, v):
    arr = _check_real(name, v)
    if arr is not None and not (np.all(np.isfinite(arr)) and np.all(arr >= 0)):
        raise ValueError(f"{name}={_fmt(v)}: must be finite and >= 0")


def _check_finite(name, v):
    arr = _check_real(name, v)
    if arr is not None and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}={_fmt(v)}: must be finite")


def _check_int(name, v, minimum):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
        raise ValueError(f"{name}={v!r}: must be an integer >= {minimum}")


def _floats(*values):
    """The values as JAX arrays of their common float dtype (weak Python scalars follow)."""
    dtype = jnp.result_type(*values, float)
    return tuple(jnp.asarray(v, dtype=dtype) for v in values)


# ----------------------------------------------------------------------------
# the exponential integral E1 and its inverse
# ----------------------------------------------------------------------------


def _series(z):
    """:math:`\\sum_{k\\ge1} (-1)^{k+1} z^k/(k\\,k!)` by Horner's rule (``E1 = -gamma - ln z + series``)."""
    coefficients = jnp.asarray(_SERIES[::-1], dtype=z.dtype)
    # a fixed-count loop: no data-dependent termination, a small program to compile
    return jax.lax.fori_loop(0, _SERIES_TERMS, lambda i, s: z * (coefficients[i] + s), jnp.zeros_like(z))


def _fraction(z):
    """The continued fraction :math:`f` with :math:`E_1(z) = e^{-z}/f(z)` (A&S 5.1.22), fixed depth.

    :math:`f = z + 1 - 1^2/(z + 3 - 2^2/(z + 5 - \\dots))`, evaluated from the tail.
    """

    def level(i, f):
        k = (_FRACTION_DEPTH - i).astype(z.dtype)
        return z + (2 * k - 1) - (k * k) / f

    return jax.lax.fori_loop(0, _FRACTION_DEPTH, level, z + (2 * _FRACTION_DEPTH + 1))


@jax.jit
def _log_exp1_of_log(u):
    """``(ln E1(z), e^z E1(z))`` at :math:`z = e^u`, without under/overflow for any real ``u``.

    The second value is :math:`-1/h'(u)` for :math:`h(u) = \\ln E_1(e^u)`.
    """
    z = jnp.exp(u)
    small = z <= _SPLIT
    zs = jnp.where(small, z, 1.0)
    us = jnp.where(small, u, 0.0)
    e_small = -np.euler_gamma - us + _series(zs)
    zl = jnp.where(small, 2 * _SPLIT, z)
    f = _fraction(zl)
    log_e = jnp.where(small, jnp.log(e_small), -zl - jnp.log(f))
    scaled = jnp.where(small, e_small * jnp.exp(zs), 1 / f)
    return log_e, scaled


@jax.jit
def _exp1_value(z):
    small = z <= _SPLIT
    zs = jnp.where(small & (z > 0), z, 1.0)
    e_small = -np.euler_gamma - jnp.log(zs) + _series(zs)
    zl = jnp.where(small, 2 * _SPLIT, z)
    e_large = jnp.exp(-zl) / _fraction(zl)
    out = jnp.where(small, e_small, e_large)
    out = jnp.where(z == 0, jnp.inf, out)
    return jnp.where(z < 0, jnp.nan, out)


@jax.custom_jvp
def _exp1(z):
    return _exp1_value(z)


@_exp1.defjvp
def _exp1_jvp(primals, tangents):
    (z,), (dz,) = primals, tangents
    # E1'(z) = -e^{-z}/z
    return _exp1(z), -jnp.exp(-z) / z * dz


def exp1(z):
    r"""The exponential integral :math:`E_1(z) = \int_z^\infty e^{-y}/y\,dy` for real :math:`z \ge 0`.

    :math:`E_1(z) = -\gamma - \ln z - \sum_{k\ge1} (-z)^k/(k\,k!)` for
    :math:`z \le 2` and :math:`e^{-z}/(z + 1 - 1/(z + 3 - 4/(z + 5 - \dots)))`
    beyond, both at a fixed depth (measured against mpmath: at most
    :math:`6\cdot10^{-15}` relative in float64, near :math:`z = 2`; a few
    :math:`10^{-6}` in float32; results below the smallest normal number
    flush to 0). :math:`E_1(0) = \infty`, :math:`E_1(\infty) = 0`, NaN for
    :math:`z < 0`. Derivative :math:`E_1'(z) = -e^{-z}/z` (exact rule).
    """
    (z,) = _floats(z)
    return _exp1(z)


@jax.jit
def _exp1_inverse_value(y):
    ok = (y > 0) & (y < jnp.inf)
    ys = jnp.where(ok, y, 1.0)
    log_y = jnp.log(ys)
    # A start to the right of the root (E1(z0) <= y), from A&S 5.1.20:
    # E1(z) < ln(1 + 1/z) gives z0 = 1/expm1(y) (in log form, no underflow), and
    # E1(z) < e^{-z} ln(1 + 1/z) < e^{-z} for z > 1/(e - 1) gives z0 = -ln y when y < 1/2.
    u_a = -ys - jnp.log(-jnp.expm1(-ys))
    u_b = jnp.log(jnp.where(ys < 0.5, -log_y, 1.0))
    u = jnp.where(ys < 0.5, jnp.minimum(u_a, u_b), u_a)

    # Newton on the concave decreasing h(u) = ln E1(e^u) - ln y: from the right
    # of the root every iterate stays right of it and the convergence is monotone.
    def newton(_, u):
        log_e, scaled = _log_exp1_of_log(u)
        return u + (log_e - log_y) * scaled

    u = jax.lax.fori_loop(0, _NEWTON_STEPS, newton, u)
    z = jnp.exp(u)
    z = jnp.where(y == jnp.inf, 0.0, jnp.where(y == 0, jnp.inf, z))
    return jnp.where((y < 0) | jnp.isnan(y), jnp.nan, z)


@jax.custom_jvp
def _exp1_inverse(y):
    return _exp1_inverse_value(y)


@_exp1_inverse.defjvp
def _exp1_inverse_jvp(primals, tangents):
    (y,), (dy,) = primals, tangents
    z = _exp1_inverse(y)
    # dz/dy = 1/E1'(z) = -z e^z = -z (e^z E1(z)) / y  (no overflow of e^z)
    ok = (y > 0) & (y < jnp.inf) & (z > 0)
    _, scaled = _log_exp1_of_log(jnp.log(jnp.where(ok, z, 1.0)))
    slope = jnp.where(ok, -jnp.where(ok, z, 1.0) * scaled / jnp.where(ok, y, 1.0), 0.0)
    return z, slope * dy


def exp1_inverse(y):
    r"""The inverse of :func:`exp1`: the :math:`z \ge 0` with :math:`E_1(z) = y`, for :math:`y \ge 0`.

    Newton's method on :math:`\ln E_1(e^u) = \ln y` in :math:`u = \ln z`
    (a concave function of :math:`u`), from a starting point above the root
    given by the bounds of A&S 5.1.20, for a fixed number of steps: converged
    to round-off for :math:`10^{-300} \le y \le 10^{300}`. For large
    :math:`y`, :math:`z \simeq e^{-\gamma - y}` (underflows to 0 beyond
    :math:`y \approx 745` in float64); for small :math:`y`,
    :math:`z \simeq \ln(1/y)`. :math:`E_1^{-1}(\infty) = 0`,
    :math:`E_1^{-1}(0) = \infty`, NaN for :math:`y < 0`. Derivative
    :math:`dz/dy = 1/E_1'(z) = -z e^{z}` (implicit-function rule).
    """
    (y,) = _floats(y)
    return _exp1_inverse(y)


# ----------------------------------------------------------------------------
# the 1-D model
# ----------------------------------------------------------------------------


@jax.jit
def _repulsion(x, kappa, eps):
    return kappa / x * jnp.exp(-x / eps)


@jax.jit
def _potential(x, kappa, eps):
    return kappa * _exp1(x / eps)


@jax.jit
def _energy(x, v, kappa, eps):
    return 0.5 * v * v + kappa * _exp1(x / eps)


@jax.jit
def _turning_point(x0, v0, kappa, eps):
    return eps * _exp1_inverse(0.5 * v0 * v0 / kappa + _exp1(x0 / eps))


def repulsion(x, kappa, eps):
    r"""The acceleration of eq. 20: :math:`\ddot x = (\kappa/x)\,e^{-x/\varepsilon}`.

    Positive (away from the wall) for :math:`x > 0`, :math:`= -dU/dx` with
    :math:`U` = :func:`potential`. ``kappa >= 0`` (a velocity squared) and
    ``eps > 0`` (a length) are checked when concrete; ``x`` is not (the model
    needs :math:`x > 0`).
    """
    _check_nonnegative("kappa", kappa)
    _check_positive("eps", eps)
    x, kappa, eps = _floats(x, kappa, eps)
    return _repulsion(x, kappa, eps)


def potential(x, kappa, eps):
    r"""The potential energy of eq. 20 (per unit mass): :math:`U(x) = \kappa\,E_1(x/\varepsilon)`.

    :math:`U(x) = \int_x^\infty (\kappa/s)\,e^{-s/\varepsilon}\,ds`, zero at
    infinity, :math:`\simeq \kappa(-\gamma - \ln(x/\varepsilon))` near the wall.
    """
    _check_nonnegative("kappa", kappa)
    _check_positive("eps", eps)
    x, kappa, eps = _floats(x, kappa, eps)
    return _potential(x, kappa, eps)


def energy(x, v, kappa, eps):
    r"""The Hamiltonian of eq. 20 (per unit mass): :math:`H = v^2/2 + \kappa\,E_1(x/\varepsilon)`."""
    _check_finite("v", v)
    _check_nonnegative("kappa", kappa)
    _check_positive("eps", eps)
    x, v, kappa, eps = _floats(x, v, kappa, eps)
    return _energy(x, v, kappa, eps)


def turning_point(x0, v0, kappa, eps):
    r"""The turning point :math:`x^*` of a point leaving :math:`x_0` at velocity :math:`v_0` (eq. 21).

    The root of energy conservation between :math:`(x_0, v_0)` and
    :math:`(x^*, 0)`:

    .. math::
        x^* = \varepsilon\,E_1^{-1}\!\Big(\frac{v_0^2}{2\kappa}
              + E_1(x_0/\varepsilon)\Big) \;\le\; x_0

    For :math:`v_0 \le 0` it is the distance of closest approach; the sign of
    :math:`v_0` does not enter (for :math:`v_0 > 0` it is where the time-reversed
    motion stops). Smooth in all arguments, with exact derivatives
    (:func:`exp1_inverse`). ``kappa = 0`` gives :math:`x^* = 0` (no repulsion)
    for :math:`v_0 \ne 0`.
    """
    _check_positive("x0", x0)
    _check_finite("v0", v0)
    _check_nonnegative("kappa", kappa)
    _check_positive("eps", eps)
    x0, v0, kappa, eps = _floats(x0, v0, kappa, eps)
    return _turning_point(x0, v0, kappa, eps)


def coefficient_for_rebound(ratio, initial_ratio=None):
    r"""The coefficient :math:`c` of :math:`\kappa = c\,v_0^2` that puts the turning point at ``ratio`` :math:`\cdot\,\varepsilon`.

    From eq. 21, :math:`c = 1/(2E_1(x^*/\varepsilon))` for a point coming from
    far away (the default ``initial_ratio=None``, :math:`x_0/\varepsilon \to
    \infty`); with ``initial_ratio`` :math:`= x_0/\varepsilon` the exact
    :math:`c = 1/(2(E_1(x^*/\varepsilon) - E_1(x_0/\varepsilon)))`, which
    needs ``ratio < initial_ratio``. E.g. ``ratio = 1`` gives :math:`c \approx
    2.279`, ``ratio = 0.5`` gives :math:`c \approx 0.893`. Inverse of
    :func:`rebound_ratio`.
    """
    _check_positive("ratio", ratio)
    if initial_ratio is None:
        (ratio,) = _floats(ratio)
        return 0.5 / _exp1(ratio)
    _check_positive("initial_ratio", initial_ratio)
    if _concrete(ratio, initial_ratio) and not np.all(np.asarray(ratio) < np.asarray(initial_ratio)):
        raise ValueError(f"ratio={_fmt(ratio)} with initial_ratio={_fmt(initial_ratio)}: the turning point "
                         f"must be closer to the wall than the start (ratio < initial_ratio)")
    ratio, initial_ratio = _floats(ratio, initial_ratio)
    return 0.5 / (_exp1(ratio) - _exp1(initial_ratio))


def rebound_ratio(coefficient, initial_ratio=None):
    r"""The rebound distance :math:`x^*/\varepsilon = E_1^{-1}(1/(2c))` given by :math:`\kappa = c\,v_0^2`.

    Independent of :math:`v_0` and :math:`\varepsilon` (the rebound scaling of
    eq. 21). With ``initial_ratio`` :math:`= x_0/\varepsilon`, the exact
    :math:`E_1^{-1}(1/(2c) + E_1(x_0/\varepsilon))`. Inverse of
    :func:`coefficient_for_rebound`.
    """
    _check_positive("coefficient", coefficient)
    if initial_ratio is None:
        (c,) = _floats(coefficient)
        return _exp1_inverse(0.5 / c)
    _check_positive("initial_ratio", initial_ratio)
    c, initial_ratio = _floats(coefficient, initial_ratio)
    return _exp1_inverse(0.5 / c + _exp1(initial_ratio))


def stiffness(v_approach, coefficient=None, *, rebound=None):
    r"""The collision coefficient :math:`\kappa = c\,v^2` for an approach velocity :math:`v`.

    Give at most one of ``coefficient`` :math:`c > 0` and ``rebound`` :math:`=
    x^*/\varepsilon` (then :math:`c` = ``coefficient_for_rebound(rebound)``);
    neither means :data:`DEFAULT_STIFFNESS` (:math:`x^* = \varepsilon`).
    With this :math:`\kappa` a point arriving from :math:`x_0 \gg
    \varepsilon` at speed :math:`|v|` turns at :math:`x^* =
    \varepsilon\,E_1^{-1}(1/(2c))` whatever :math:`|v|` (eq. 21), the
    scaling recommended by the paper (:math:`\kappa_{ij}` proportional to the
    square of the relative velocity just before the collision). ``v_approach``
    may be negative or an array.
    """
    if coefficient is not None and rebound is not None:
        raise ValueError(f"coefficient={coefficient!r}, rebound={rebound!r}: give at most one of them")
    _check_finite("v_approach", v_approach)
    if rebound is not None:
        coefficient = coefficient_for_rebound(rebound)
    elif coefficient is None:
        coefficient = DEFAULT_STIFFNESS
    else:
        _check_positive("coefficient", coefficient)
    v, c = _floats(v_approach, coefficient)
    return c * v * v


# ----------------------------------------------------------------------------
# symplectic time integration of eq. 20
# ----------------------------------------------------------------------------


class Trajectory1D(NamedTuple):
    """Samples of a 1-D collision: ``t`` of shape ``(n_steps + 1,)``, ``x`` and ``v`` of shape
    ``(n_steps + 1,) + shape`` (the broadcast shape of the initial data), the initial state first."""

    t: jax.Array
    x: jax.Array
    v: jax.Array


# Triple jump (Forest & Ruth 1990; Yoshida 1990): Verlet steps of w1 dt, w0 dt, w1 dt.
_W1 = 1.0 / (2.0 - 2.0 ** (1.0 / 3.0))
_W0 = 1.0 - 2.0 * _W1


def _verlet(x, v, a, h, kappa, eps):
    """One velocity-Verlet (kick-drift-kick) step of size ``h``; ``a`` is the acceleration at ``x``."""
    v = v + 0.5 * h * a
    x = x + h * v
    a = _repulsion(x, kappa, eps)
    v = v + 0.5 * h * a
    return x, v, a


def _simulate(x0, v0, kappa, eps, dt, n_steps, order):
    x0, v0 = jnp.broadcast_arrays(x0, v0)
    weights = (1.0,) if order == 2 else (_W1, _W0, _W1)

    def step(carry, _):
        x, v, a = carry
        for w in weights:
            x, v, a = _verlet(x, v, a, w * dt, kappa, eps)
        return (x, v, a), (x, v)

    a0 = _repulsion(x0, kappa, eps)
    _, (xs, vs) = jax.lax.scan(step, (x0, v0, a0), None, length=n_steps)
    t = dt * jnp.arange(n_steps + 1, dtype=x0.dtype)
    return Trajectory1D(t, jnp.concatenate([x0[None], xs]), jnp.concatenate([v0[None], vs]))


_simulate_jit = jax.jit(_simulate, static_argnames=("n_steps", "order"))


def simulate_1d(x0, v0, kappa, eps, dt, n_steps, *, order=4):
    r"""Integrate eq. 20, :math:`\ddot x = (\kappa/x)e^{-x/\varepsilon}`, from :math:`(x_0, v_0)` for ``n_steps`` steps.

    A symplectic, time-reversible scheme in ``jax.lax.scan``: velocity Verlet
    (``order=2``; one force evaluation per step) or the 4th-order triple jump
    :math:`V(w_1\Delta t)V(w_0\Delta t)V(w_1\Delta t)` with
    :math:`w_1 = 1/(2 - 2^{1/3})`, :math:`w_0 = 1 - 2w_1` (``order=4``, the
    default; three force evaluations per step). The energy :math:`H` (see
    :func:`energy`) is conserved to :math:`O((\Delta t\,|v_0|/\varepsilon)^p)`
    without drift; resolve the collision time :math:`\varepsilon/|v_0|` (see
    the module docstring for measured errors). Differentiable (``jax.grad``
    through the scan) with respect to every argument but ``n_steps`` and
    ``order``.

    Returns a :class:`Trajectory1D` ``(t, x, v)`` with ``t = k dt``,
    ``k = 0..n_steps``.
    """
    _check_positive("x0", x0)
    _check_finite("v0", v0)
    _check_nonnegative("kappa", kappa)
    _check_positive("eps", eps)
    _check_positive("dt", dt)
    _check_int("n_steps", n_steps, 1)
    if order not in ORDERS:
        raise ValueError(f"order={order!r}: must be one of {ORDERS}")
    x0, v0, kappa, eps, dt = _floats(x0, v0, kappa, eps, dt)
    return _simulate_jit(x0, v0, kappa, eps, dt, n_steps=int(n_steps), order=order)


# ----------------------------------------------------------------------------
# Level-set collision forces
# ----------------------------------------------------------------------------

#: default :math:`c` of :math:`\kappa_{ij} = c\,v_{ij}^2` in the level-set model (:func:`level_set_collisions`);
#: larger than :data:`DEFAULT_STIFFNESS` because only the part of the skin within range pushes
LEVEL_SET_STIFFNESS = 20.0


def level_set_collisions(phis, free, kin, kappa, x, vol, h, period, eps, coefficient, skin, densities=None, gravity=None):
    r"""Collision accelerations of the free bodies from the level sets (seed eq. 22).

    The 1-D law (eq. 20) is spread over the skin of body :math:`i`; the
    distance to body :math:`j` and the direction away from it come from
    :math:`\phi_j` (exact signed distances, :math:`\phi > 0` inside):
    :math:`d_j = -\phi_j`, :math:`n_j = -\nabla\phi_j`. The force on body
    :math:`i` is

    .. math::  F_i = \sum_{j\ne i}\mu_{ij}\,\frac{1}{P_i}\int\delta_\sigma(\phi_i)\,
               \frac{\kappa_{ij}}{d_j}e^{-d_j/\varepsilon}\,n_j\,dx,
               \qquad P_i = \int\delta_\sigma(\phi_i)\,dx,

    the skin average of the 1-D acceleration times the reduced mass
    :math:`\mu_{ij} = m_im_j/(m_i + m_j)` (:math:`m_i` for a wall or any
    prescribed body), so that the gap between two bodies obeys eq. 20 with
    :math:`\kappa` scaled by the fraction of the skin within range, and the
    forces on two equal bodies are equal and opposite. The torque is the
    moment of the same density about :math:`X_i`. Points of the skin inside
    body :math:`j` (an overlap) take :math:`d_j = \varepsilon/20`.

    **Stiffness** (eq. 21: :math:`\kappa_{ij}` proportional to the squared
    approach speed just before the collision): while the pair is farther
    apart than :math:`3\varepsilon`, :math:`\kappa_{ij} = c\,(v_{ij}^2 + v_g^2)`
    with :math:`v_{ij}` the approach speed along the contact normal and
    :math:`v_g^2 = |g|\varepsilon` a floor that lets a body rest on another
    under gravity; within :math:`3\varepsilon` it is frozen (it can only grow),
    so the rebound happens at a distance :math:`O(\varepsilon)` whatever the
    speed. The gap is the soft minimum
    :math:`-\varepsilon\log\langle e^{-d_j/\varepsilon}\rangle_{\mathrm{skin}\,i}`
    (about :math:`2\varepsilon` above the true one, so the threshold on it is
    :math:`5\varepsilon`) and the switch a logistic blend over :math:`\varepsilon/2`, so that the
    whole model is smooth in the poses (gradients through a collision).

    Args:
      phis: the level sets of all bodies on the grid, each ``(*shape)``.
      free: which bodies are free (a tuple of bools).
      kin: the stacked :class:`~jvortex.bodies.pose.Pose` at the step's start (positions and velocities).
      kappa: the stiffness state ``(n, n)``.
      x: node coordinates ``(*shape, d)``; ``vol`` the cell volume; ``h`` the spacing;
      ``period`` the periodic box lengths (:func:`jvortex.bodies.motions.displacement`).
      eps: the range :math:`\varepsilon`; ``coefficient``: :math:`c`;
      skin: the half-width :math:`\sigma` of the skin delta.
      densities: the density of each body (``None`` for prescribed ones).
      gravity: the gravity vector (for the floor :math:`v_g`).

    Returns ``(acc (n, d), ang_acc (n,), kappa (n, n))``: the accelerations
    :math:`F_i/m_i`, :math:`T_i/J_i` (zero for prescribed bodies; 2-D torque only) and
    the new stiffness.
    """
    from jvortex.bodies.levelset import delta, gradient, heaviside
    from jvortex.bodies.motions import displacement

    n, nd = len(phis), x.shape[-1]
    dtype = x.dtype
    g2 = 0.0 if gravity is None else jnp.sum(jnp.asarray(gravity, dtype) ** 2)
    floor = jnp.sqrt(g2) * eps
    H = [heaviside(p, skin) for p in phis]
    mass = [None if not free[i] else jnp.asarray(densities[i], dtype) * jnp.sum(H[i]) * vol for i in range(n)]
    grads = [gradient(p, h) for p in phis]
    acc = [jnp.zeros(nd, dtype) for _ in range(n)]
    ang = [jnp.zeros((), dtype) for _ in range(n)]
    kappa_new = kappa
    for i in range(n):
        if not free[i]:
            continue
        rx = displacement(x, kin.position[i], period)
        r = [rx[..., k] for k in range(nd)]
        w = delta(phis[i], skin)
        P = jnp.sum(w) * vol
        polar = jnp.sum(H[i] * sum(rk**2 for rk in r)) / jnp.sum(H[i])  # J_i / m_i
        for j in range(n):
            if j == i:
                continue
            d = jnp.maximum(-phis[j], eps / 20)
            nrm = [-grads[j][k] for k in range(nd)]
            weight = w * jnp.exp(-d / eps)
            # the pair's stiffness from the approach speed along the contact normal
            ndir = jnp.stack([jnp.sum(weight * nk) for nk in nrm])
            ndir = ndir / jnp.maximum(jnp.linalg.norm(ndir), jnp.finfo(dtype).tiny ** 0.5)
            rel = kin.velocity[i] - (kin.velocity[j] if free[j] else 0.0 * kin.velocity[i])
            v = jnp.maximum(-jnp.sum(rel * ndir), 0.0)  # a sum, not a dot: full precision on any device
            # a smooth gap: the soft minimum of d_j over the skin, -eps log <exp(-d_j/eps)>_skin (smooth in the
            # poses, so gradients through a collision are those of a smooth map; it exceeds the true gap by about
            # eps log(skin / contact patch), some 2 eps); the stiffness follows the approach speed beyond a soft gap
            # of 5 eps (a true gap of about 3 eps) and is frozen (it can only grow) within, blended over eps/2
            gap = -eps * jnp.log(jnp.maximum(jnp.sum(weight) / jnp.sum(w), jnp.finfo(dtype).tiny))
            k_out = coefficient * (v**2 + floor)
            far = jax.nn.sigmoid((gap - 5 * eps) / (0.5 * eps))
            k_ij = far * k_out + (1 - far) * jnp.maximum(kappa[i, j], k_out)
            kappa_new = kappa_new.at[i, j].set(k_ij.astype(kappa.dtype))
            mu = 1.0 if not free[j] else mass[j] / (mass[i] + mass[j])  # mu_ij / m_i
            dens = w * repulsion(d, k_ij, eps)
            a = mu * jnp.stack([jnp.sum(dens * nk) for nk in nrm]) * vol / P
            acc[i] = acc[i] + a
            if nd == 2:
                ang[i] = ang[i] + mu * jnp.sum(dens * (r[0] * nrm[1] - r[1] * nrm[0])) * vol / (P * polar)
    return jnp.stack(acc), jnp.stack(ang), kappa_new
