r"""Level-set tools on grid arrays: smoothed Heaviside, 1-D and surface deltas.

Conventions
-----------
* ``phi`` is a 2-D or 3-D array of level-set values on a uniform grid of
  spacing ``h`` (the same on every axis, as :class:`jvortex.core.grid.Grid`);
  :math:`\phi > 0` **inside** the solid, :math:`\Gamma = \{\phi = 0\}`.
  The functions work on any number of axes: ``phi.ndim`` is the dimension
  :math:`d` (use ``jax.vmap`` for batches).
* A *surface delta* is a grid array :math:`\delta_\Gamma` such that
  :math:`\int_\Gamma f\,ds \approx h^d\sum_{ij} f_{ij}\,(\delta_\Gamma)_{ij}`
  (:func:`surface_integral`); :func:`perimeter` is that sum with :math:`f=1`
  (the perimeter in 2-D, the area in 3-D).
* Everything is pure ``jax.numpy``: ``jit``/``vmap``/``grad`` friendly. Norms
  and quotients use the double-``where`` trick, so gradients stay finite where
  :math:`|\nabla\phi| = 0` (the surface delta is defined as zero there).
* Widths: ``eps`` is the smoothing half-width :math:`\varepsilon` (a length);
  ``None`` means :data:`DEFAULT_WIDTH` grid spacings. A concrete ``eps`` below
  ``h`` raises ``ValueError`` (a kernel narrower than the grid is not resolved).

Surface deltas
--------------
``regularized_surface_delta``
    :math:`\delta_\varepsilon(\phi)|\nabla\phi|` with the cosine kernel and a
    fixed width. Simple and smooth, but its lattice sums are not consistent
    for interfaces oblique to the grid (Engquist, Tornberg & Tsai 2005): on
    the ellipse of ``jvortex validate ellipse-perimeter`` the error stalls
    near 1e-4 relative.
``smereka_delta``
    Smereka's (2006) first-order discrete delta, built from the grid-line
    crossings of the interface (one cell wide); about order 1.5 on the ellipse.
``renormalized_delta``
    A regularised delta whose width is rescaled per grid point to
    :math:`h|\nabla\phi|_1` in units of :math:`\phi` (the scaling of Engquist,
    Tornberg & Tsai 2005), with a B-spline kernel whose integer translates
    reproduce polynomials (Strang & Fix). This is **our reading** of the
    "renormalisation" of Cottet's notes (not confirmed against its source).
    With the cubic B-spline and centred gradients it is second order like the
    seed's column; with the quintic B-spline and fourth-order gradients it is
    the most accurate method here (about fourth order on the ellipse); in 3-D
    use ``kernel="bspline5c"`` (zero second moment).

References
----------
* P. Smereka, "The numerical approximation of a delta function with
  application to level set methods", J. Comput. Phys. 211 (2006) 77-90.
* B. Engquist, A.-K. Tornberg and R. Tsai, "Discretization of Dirac delta
  functions in level set methods", J. Comput. Phys. 207 (2005) 28-51.
* M. Sussman, P. Smereka and S. Osher, "A level set approach for computing
  solutions to incompressible two-phase flow", J. Comput. Phys. 114 (1994)
  146-159 (the sine-smoothed Heaviside).
* G.-H. Cottet and E. Maitre, "A level set method for fluid-structure
  interactions with immersed surfaces", Math. Models Methods Appl. Sci. 16
  (2006) 415-438 (the likely source of the seed's comparison; unconfirmed).
* J. J. Monaghan, "Extrapolating B splines for interpolation", J. Comput.
  Phys. 60 (1985) 253-262 (the second-moment correction :math:`(3W + xW')/2`).
* G. Strang and G. Fix, "A Fourier analysis of the finite element variational
  method" (1971): a kernel whose integer translates reproduce polynomials of
  degree < p has a Fourier transform with zeros of order p at
  :math:`2\pi m`, :math:`m \ne 0`.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

__all__ = [
    "DEFAULT_WIDTH",
    "KERNELS",
    "METHODS",
    "heaviside",
    "delta",
    "gradient",
    "regularized_surface_delta",
    "smereka_delta",
    "renormalized_delta",
    "surface_integral",
    "perimeter",
]

#: Default smoothing half-width :math:`\varepsilon` of :func:`heaviside`,
#: :func:`delta` and the cosine surface deltas, in grid spacings
#: (:math:`\varepsilon = 1.5h`): the transition of :math:`H_\varepsilon` spans
#: three cells, and, the width being a half-integer number of cells, the
#: translates of :math:`\delta_\varepsilon` by :math:`h` sum to :math:`1/h`
#: (grid-aligned interfaces are integrated exactly).
DEFAULT_WIDTH = 1.5

#: Kernels of :func:`renormalized_delta` and their natural half-widths in
#: units of the rescaled spacing :math:`h|\nabla\phi|_1` (``None``: any
#: ``eps``; :data:`DEFAULT_WIDTH` grid spacings by default).
KERNELS = {"cosine": None, "bspline3": 2, "bspline5": 3, "bspline5c": 3}

#: The methods of :func:`perimeter`.
METHODS = ("smereka", "regularized", "renormalized")


# ----------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------


def _is_tracer(v) -> bool:
    return isinstance(v, jax.core.Tracer)


def _check_spacing(h):
    if not _is_tracer(h) and not (math.isfinite(float(h)) and float(h) > 0):
        raise ValueError(f"h={h!r}: the grid spacing must be finite and > 0")


def _check_width(eps, h, name="eps"):
    """``eps >= h`` when both are concrete (a width below the grid spacing is an error)."""
    _check_spacing(h)
    if _is_tracer(eps) or _is_tracer(h):
        return
    e, hh = float(eps), float(h)
    if not math.isfinite(e) or e < hh * (1 - 1e-12):
        raise ValueError(f"{name}={e!r} with h={hh!r}: a smoothing width below the grid spacing is not "
                         f"resolved; use {name} >= h (default {DEFAULT_WIDTH} h)")


def _width(eps, h, default=DEFAULT_WIDTH):
    eps = default * h if eps is None else eps
    _check_width(eps, h)
    return eps


def _check_phi(phi):
    phi = jnp.asarray(phi)
    if phi.ndim not in (2, 3):
        raise ValueError(f"phi.shape={phi.shape}: a level set on a 2-D or 3-D grid is expected")
    if min(phi.shape) < 3:
        raise ValueError(f"phi.shape={phi.shape}: every axis needs at least 3 nodes")
    return phi


def _safe_div(num, den):
    """``num / den`` where ``den != 0``, else 0; finite gradients (double where)."""
    ok = den != 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), 0.0)


def _safe_norm(g):
    """Euclidean norm over the leading axis with a finite gradient at 0."""
    sq = jnp.sum(g * g, axis=0)
    ok = sq > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def _shift(f, axis, k):
    """``f[i + k]`` along ``axis``, replicating the edge values beyond the array."""
    n = f.shape[axis]
    idx = jnp.clip(jnp.arange(n) + k, 0, n - 1)
    return jnp.take(f, idx, axis=axis)


# ----------------------------------------------------------------------------
# 1-D regularised Heaviside and delta
# ----------------------------------------------------------------------------


def heaviside(phi, eps):
    r"""Smoothed Heaviside (characteristic function) :math:`\chi = H_\varepsilon(\phi)`.

    .. math::
        H_\varepsilon(\phi) = \begin{cases} 0 & \phi < -\varepsilon\\
        \tfrac12\big(1 + \phi/\varepsilon + \sin(\pi\phi/\varepsilon)/\pi\big)
        & |\phi| \le \varepsilon\\ 1 & \phi > \varepsilon\end{cases}

    :math:`C^1`, monotone, :math:`H_\varepsilon(0) = 1/2`, and
    :math:`H_\varepsilon' = \delta_\varepsilon` (:func:`delta`). ``eps`` is the
    half-width, a length (e.g. ``DEFAULT_WIDTH * h``).
    """
    phi = jnp.asarray(phi)
    r = phi / eps
    inside = jnp.abs(r) <= 1
    # Evaluated without cancellation: with x = pi (1 - |r|), the tail is
    # (x - sin x) / (2 pi), by its Taylor series for x < 1 (float32 would
    # otherwise lose it below ~4e-8, which lam*dt ~ 1e6 turns into percent
    # errors of the penalized velocity), and H(r) = 1 - H(-r) for r > 0.
    ra = jnp.where(inside, jnp.where(r <= 0, r, -r), 0.0)  # -|r| with one-sided derivatives at 0
    x = jnp.pi * (1 + ra)
    small = x < 1
    xs = jnp.where(small, x, 0.0)
    x2 = xs * xs
    series = xs * x2 / 6 * (1 - x2 / 20 * (1 - x2 / 42 * (1 - x2 / 72 * (1 - x2 / 110))))
    tail = jnp.where(small, series, x - jnp.sin(x)) / (2 * jnp.pi)
    tail = jnp.where(tail > 0, tail, 0.0)  # never negative (no convex-combination breach in u_lambda)
    mid = jnp.where(r <= 0, tail, 1 - tail)
    return jnp.where(inside, mid, jnp.where(r > 0, 1.0, 0.0))


def delta(phi, eps):
    r"""Regularised 1-D delta :math:`\delta_\varepsilon(\phi) = H_\varepsilon'(\phi)`.

    :math:`\delta_\varepsilon(\phi) = (1 + \cos(\pi\phi/\varepsilon))/(2\varepsilon)`
    for :math:`|\phi| < \varepsilon`, else 0: :math:`C^1`, even,
    :math:`\int\delta_\varepsilon = 1`; its translates by a spacing
    :math:`\Delta` sum to :math:`1/\Delta` when :math:`\varepsilon/\Delta` is
    an integer or a half-integer :math:`\ge 1`.
    """
    phi = jnp.asarray(phi)
    r = phi / eps
    inside = jnp.abs(r) < 1
    rs = jnp.where(inside, r, 0.0)
    return jnp.where(inside, (1 + jnp.cos(jnp.pi * rs)) / (2 * eps), 0.0)


# ----------------------------------------------------------------------------
# gradient
# ----------------------------------------------------------------------------


def gradient(phi, h, order: int = 2):
    r"""Finite-difference gradient of a grid array: shape ``(phi.ndim, *phi.shape)``.

    ``order=2``: centred differences :math:`(\phi_{i+1}-\phi_{i-1})/2h` inside,
    second-order one-sided :math:`\mp(3\phi_0 - 4\phi_{\pm1} + \phi_{\pm2})/2h`
    on the first and last node of each axis.
    ``order=4``: the fourth-order centred stencil
    :math:`(8(\phi_{i+1}-\phi_{i-1}) - (\phi_{i+2}-\phi_{i-2}))/12h` inside,
    the second-order stencils on the two outer nodes of each side.
    No periodic wrap: level sets of bodies are not periodic, and every axis
    needs at least 3 nodes (5 for ``order=4``).
    """
    if order not in (2, 4):
        raise ValueError(f"order={order!r}: allowed values are (2, 4)")
    phi = jnp.asarray(phi)
    out = []
    for a in range(phi.ndim):
        n = phi.shape[a]
        if n < (3 if order == 2 else 5):
            raise ValueError(f"phi.shape={phi.shape}: order={order} differences need at least "
                             f"{3 if order == 2 else 5} nodes per axis")
        p1, m1 = _shift(phi, a, 1), _shift(phi, a, -1)
        g = (p1 - m1) / (2 * h)
        if order == 4:
            g4 = (8 * (p1 - m1) - (_shift(phi, a, 2) - _shift(phi, a, -2))) / (12 * h)
            i = jnp.arange(n).reshape([-1 if b == a else 1 for b in range(phi.ndim)])
            g = jnp.where((i >= 2) & (i <= n - 3), g4, g)
        t = lambda k: jax.lax.index_in_dim(phi, k, a)  # noqa: E731
        lo = (-3 * t(0) + 4 * t(1) - t(2)) / (2 * h)
        hi = (3 * t(n - 1) - 4 * t(n - 2) + t(n - 3)) / (2 * h)
        mid = jax.lax.slice_in_dim(g, 1, n - 1, axis=a)
        out.append(jnp.concatenate([lo, mid, hi], axis=a))
    return jnp.stack(out)


# ----------------------------------------------------------------------------
# surface deltas
# ----------------------------------------------------------------------------


def regularized_surface_delta(phi, h, eps=None, order: int = 2):
    r"""The regularised surface delta :math:`\delta_\Gamma = \delta_\varepsilon(\phi)\,|\nabla\phi|`.

    :func:`delta` (cosine kernel, half-width ``eps``, default
    :data:`DEFAULT_WIDTH` ``* h``) times the norm of the finite-difference
    gradient (:func:`gradient` of ``order``). For a signed distance the
    continuous integral is exact (the kernel is even), but the lattice sum is
    not: for interfaces oblique to the grid the error does not vanish as
    :math:`h \to 0` at fixed :math:`\varepsilon/h` (Engquist, Tornberg & Tsai
    2005); on the ellipse of ``jvortex validate ellipse-perimeter`` the mean
    relative error stalls near 1e-4 (9e-5 at :math:`h = 1/160`).
    """
    phi = _check_phi(phi)
    eps = _width(eps, h)
    return delta(phi, eps) * _safe_norm(gradient(phi, h, order))


def smereka_delta(phi, h):
    r"""Smereka's first-order discrete delta (J. Comput. Phys. 211 (2006) 77-90, eq. 21).

    .. math::
        \delta_{ij} = \sum_{a}\big(\delta^{(+a)}_{ij} + \delta^{(-a)}_{ij}\big),\qquad
        \delta^{(\pm a)}_{ij} = \frac{|\phi_{ij\pm e_a}\,D^0_a\phi_{ij}|}
        {h^2\,|D^\pm_a\phi_{ij}|\;|\nabla^0\phi_{ij}|}

    where :math:`\delta^{(+a)}` is taken when :math:`\phi_{ij}\phi_{ij+e_a} \le 0`
    and :math:`\delta^{(-a)}` when :math:`\phi_{ij}\phi_{ij-e_a} < 0` (zero
    otherwise; the asymmetry counts a node with :math:`\phi = 0` once),
    :math:`D^\pm_a` are one-sided and :math:`D^0_a` centred differences and
    :math:`|\nabla^0\phi|` the norm of the centred gradient. Equivalently, each
    grid-line crossing of :math:`\Gamma` is spread to its two nodes by linear
    interpolation (weight :math:`|\phi_{\pm}|/|\phi_{\pm}-\phi_{ij}|` per
    :math:`h`), times :math:`|\partial_a\phi|/|\nabla\phi|`. Smereka adds a
    tiny constant under the square root of :math:`|\nabla^0\phi|`; here the
    term is zero where the gradient vanishes (double ``where``). Nodes on the
    array edge have no outer neighbour; the edge uses one-sided differences
    (:func:`gradient`). Works in 2-D and 3-D.
    """
    phi = _check_phi(phi)
    _check_spacing(h)
    g = gradient(phi, h)
    gnorm = _safe_norm(g)
    out = jnp.zeros_like(phi)
    for a in range(phi.ndim):
        w = _safe_div(jnp.abs(g[a]), gnorm)  # |D0_a phi| / |grad0 phi|
        for k in (1, -1):
            nb = _shift(phi, a, k)
            cross = phi * nb <= 0 if k == 1 else phi * nb < 0
            jump = jnp.abs(nb - phi)
            ok = cross & (jump > 0)
            frac = jnp.where(ok, jnp.abs(nb) / jnp.where(ok, jump, 1.0), 0.0)  # 1 - theta
            out = out + frac * w / h
    return out


def _bspline3(r):
    r = jnp.abs(r)
    return jnp.where(r < 1, 2 / 3 - r * r + 0.5 * r**3, jnp.where(r < 2, (2 - jnp.minimum(r, 2)) ** 3 / 6, 0.0))


def _bspline5(r):
    r = jnp.abs(r)
    p = lambda t: jnp.maximum(t, 0.0) ** 5  # noqa: E731
    return jnp.where(r < 3, (p(3 - r) - 6 * p(2 - r) + 15 * p(1 - r)) / 120, 0.0)


def _bspline5c(r):
    """(3 B5 + r B5') / 2: Monaghan's second-moment correction (as M4' from B3) of the quintic B-spline."""
    s = jnp.abs(r)
    p4 = lambda t: jnp.maximum(t, 0.0) ** 4  # noqa: E731
    d = -(p4(3 - s) - 6 * p4(2 - s) + 15 * p4(1 - s)) / 24
    return jnp.where(s < 3, 0.5 * (3 * _bspline5(s) + s * d), 0.0)


def _cosine(r, w):
    inside = jnp.abs(r) < w
    rs = jnp.where(inside, r, 0.0)
    return jnp.where(inside, (1 + jnp.cos(jnp.pi * rs / w)) / (2 * w), 0.0)


def renormalized_delta(phi, h, kernel: str = "bspline3", eps=None, order: int = 2):
    r"""A regularised surface delta with a per-point renormalised width.

    .. math::
        \delta_\Gamma = \frac{1}{\Delta_{ij}}\,K\!\Big(\frac{\phi_{ij}}{\Delta_{ij}}\Big)\,|\nabla\phi_{ij}|_2,
        \qquad \Delta_{ij} = h\,|\nabla\phi_{ij}|_1 = h\sum_a|\partial_a\phi_{ij}|

    (gradients by :func:`gradient` of ``order``; zero where
    :math:`\nabla\phi = 0`). For a distance function this is the regularised
    delta of half-width :math:`w\,h\,|n|_1` (:math:`w` the kernel's
    half-width in units of :math:`\Delta`), the width scaling of Engquist,
    Tornberg & Tsai (J. Comput. Phys. 207 (2005) 28-51). Why it works: across
    a straight interface whose normal is along a primitive integer vector
    :math:`k`, the grid values of :math:`\phi/\Delta` are the multiples of
    :math:`1/|k|_1`, each equally often, and a kernel whose integer
    translates sum to one sums exactly on any such lattice, whatever its
    offset; a fixed width sees the spacing :math:`h/(|k|_2\varepsilon)`
    instead and is exact only for special directions. ``kernel``:

    * ``"bspline3"`` (default): the cubic B-spline (support :math:`|r| < 2`,
      :math:`C^2`). Its integer translates reproduce cubics, so its transform
      has fourth-order zeros at :math:`2\pi m`: the lattice errors of curved
      interfaces (curvature, the varying :math:`\Delta`) cancel too. Second
      order on the ellipse with ``order=2`` (the gradient's :math:`O(h^2)`
      error dominates), ~1e-7 relative at :math:`h = 1/160` with ``order=4``.
    * ``"bspline5"``: the quintic B-spline (support :math:`|r| < 3`,
      :math:`C^4`, sixth-order zeros). With ``order=4`` about fourth order on
      the ellipse (mean relative error ~1e-9 at :math:`h = 1/160`), at the
      price of the widest support (:math:`3h|n|_1`, up to :math:`3\sqrt d\,h`).
    * ``"bspline5c"``: :math:`(3B_5 + rB_5')/2`, the quintic B-spline with
      its second moment removed (the construction of Monaghan's :math:`M_4'`
      from the cubic B-spline), :math:`C^3`, fifth-order zeros. In 3-D the
      area of the parallel surface at distance :math:`r` carries the factor
      :math:`(1-\kappa_1 r)(1-\kappa_2 r)`, so a kernel of variance
      :math:`\sigma^2` errs by :math:`K\sigma^2` (:math:`K` the Gaussian
      curvature): the B-splines (:math:`\sigma^2 = \Delta^2/3`,
      :math:`\Delta^2/2`) are second order in 3-D whatever the gradient;
      this kernel is not (sphere of radius 0.9: ~1e-6 relative at
      :math:`h = 0.05`, ``order=4``). In 2-D the factor is linear in
      :math:`r`, which an even kernel integrates exactly.
    * ``"cosine"``: :func:`delta`'s kernel with half-width ``eps`` (default
      :data:`DEFAULT_WIDTH` ``* h``) rescaled by :math:`|n|_1`, the literal
      ETT rescaling of the cosine delta: only its zeroth moment is exact, and
      on the ellipse it stalls near 1e-4 like the plain one.

    ``eps`` is only for ``"cosine"``; the B-splines have fixed widths (their
    polynomial reproduction holds at integer multiples of :math:`\Delta` only).

    Provenance: Cottet's lecture notes (the seed) compare a "renormalisation"
    with Smereka's delta on the ellipse perimeter, with about second order;
    we could not confirm its definition. This function is **our reading** of
    it: the regularised delta renormalised per point so that the lattice sum
    across any straight interface is exact, which is what makes the method
    second order. The B-spline kernels are our choice, not the seed's.
    """
    if kernel not in KERNELS:
        raise ValueError(f"kernel={kernel!r}: unknown; allowed values are {tuple(KERNELS)}")
    phi = _check_phi(phi)
    if kernel == "cosine":
        w = _width(eps, h) / h
    else:
        if eps is not None:
            raise ValueError(f"eps={eps!r}: only the 'cosine' kernel takes a width; kernel={kernel!r} has "
                             f"the fixed half-width {KERNELS[kernel]} h |grad phi|_1")
        w = None
        _check_spacing(h)
    g = gradient(phi, h, order)
    spacing = h * jnp.sum(jnp.abs(g), axis=0)  # Delta = h |grad phi|_1
    r = _safe_div(phi, spacing)
    if kernel == "cosine":
        k = _cosine(r, w)
    elif kernel == "bspline3":
        k = _bspline3(r)
    elif kernel == "bspline5":
        k = _bspline5(r)
    else:
        k = _bspline5c(r)
    # where Delta = 0 the gradient vanishes: no interface can be located there
    return jnp.where(spacing > 0, _safe_div(k, spacing) * _safe_norm(g), 0.0)


# ----------------------------------------------------------------------------
# integrals
# ----------------------------------------------------------------------------


def surface_integral(f, delta_field, h):
    r""":math:`\int_\Gamma f\,ds \approx h^d \sum f\,\delta_\Gamma`, :math:`d` = ``delta_field.ndim``.

    ``f`` is a grid array of the same shape (or a scalar) and ``delta_field``
    a surface delta of this module.
    """
    delta_field = jnp.asarray(delta_field)
    return h**delta_field.ndim * jnp.sum(f * delta_field)


def perimeter(phi, h, method: str = "renormalized", **options):
    r"""Measure of :math:`\Gamma = \{\phi = 0\}`: the perimeter in 2-D, the area in 3-D.

    ``method``: ``"smereka"`` (:func:`smereka_delta`), ``"regularized"``
    (:func:`regularized_surface_delta`) or ``"renormalized"``
    (:func:`renormalized_delta`, the default); ``options`` go to that function
    (``eps``, ``order``, ``kernel``). Mean relative errors on the ellipse of
    ``jvortex validate ellipse-perimeter`` at :math:`h = 1/80` (10 random
    placements): smereka 1e-4, regularized 1e-4, renormalized 2.4e-5
    (``bspline3``, ``order=2``), 6.5e-9 (``kernel="bspline5", order=4``),
    1.3e-7 (``kernel="bspline5c", order=4``).
    """
    if method not in METHODS:
        raise ValueError(f"method={method!r}: unknown; allowed values are {METHODS}")
    if method == "smereka":
        d = smereka_delta(phi, h, **options)
    elif method == "regularized":
        d = regularized_surface_delta(phi, h, **options)
    else:
        d = renormalized_delta(phi, h, **options)
    return surface_integral(1.0, d, h)
