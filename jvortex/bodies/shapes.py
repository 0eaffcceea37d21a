r"""Signed distance functions (SDFs) of solid bodies, as differentiable pytrees.

Conventions
-----------
* :math:`\phi(x) > 0` **inside** the solid, :math:`\phi(x) < 0` outside, and
  :math:`|\phi(x)|` is the Euclidean distance from :math:`x` to the boundary
  (exactly, or to the documented accuracy for the sampled shapes).
* A shape is called on points ``x`` of shape ``(..., d)`` (last axis: the
  coordinates) and returns ``phi`` of shape ``(...)``: ``phi = shape(x)``.
* Every shape is a frozen dataclass and a JAX pytree: array parameters (radii,
  semi-axes, vertices, offsets, ...) are the leaves, so ``jax.grad``,
  ``jax.jit`` and ``jax.vmap`` (e.g. over a batch of radii) apply to shapes
  directly; integers (sample counts, the dimension of a :class:`Ball`) are
  static metadata. The pytree node is the dataclass node that
  ``jax.tree_util.register_dataclass`` builds (same leaves, metadata and key
  paths), except that rebuilding a shape from its leaves does not call
  ``__init__``: a tree of gradients, of optimizer state or of tracers is a
  valid tree even though its "radius" may be negative (see :func:`_pytree`).
* A batch of shapes is a shape whose leaves carry a leading batch axis,
  e.g. ``Circle(jnp.array([0.5, 1.0]))``; it is meant for ``jax.vmap``, which
  maps every leaf, so batch all the leaves of the shape (or ``vmap`` a
  function that builds the shape from a batched parameter). Calling a batched
  shape directly is not supported.
* Parameters are checked when a shape is constructed with concrete values
  (``ValueError`` naming the argument, its value and what is allowed); values
  that are JAX tracers (inside ``jit``/``grad``/``vmap``) are not checked.
* Primitives are defined in their **body frame**: centred at the origin and
  axis aligned. :class:`Transformed` places a shape in the world frame.
* ``shape.area()`` is the exact area (2-D) or volume (:class:`Ball`,
  :class:`Box` in N-D) of the solid the shape describes; CSG shapes raise
  ``NotImplementedError``.

Shapes
------
Exact SDFs:
  :class:`Circle`, :class:`Ball` (N-D), :class:`Ellipse` (true Euclidean
  distance, iterative closest point), :class:`Box` (N-D, optionally rounded),
  :class:`RoundedRectangle` (2-D :class:`Box`), :class:`Polygon`; in 3-D
  :class:`Ellipsoid` (true distance, Eberly's root), :class:`Cylinder` (finite),
  :class:`Capsule`, :class:`Torus`.
Sampled (the SDF of the polygon through boundary samples, documented error):
  :class:`NACA` (4-digit airfoil), :class:`FourierStar`.
Combinations:
  :class:`Union`, :class:`Intersection`, :class:`Difference` (CSG by max/min),
  :class:`Transformed` (rigid motion: an angle in 2-D, a unit quaternion in 3-D);
  :func:`rotation` (2x2 rotation matrix).

References
----------
* I. H. Abbott and A. E. von Doenhoff, *Theory of Wing Sections*, Dover, 1959,
  ch. 6 (the NACA 4-digit thickness distribution and mean line).
* D. Eberly, *Distance from a Point to an Ellipse, an Ellipsoid, or a
  Hyperellipsoid*, Geometric Tools (the closest point lies in the quadrant of
  the query point and is the unique stationary point there).
* S. Osher and R. Fedkiw, *Level Set Methods and Dynamic Implicit Surfaces*,
  Springer, 2003 (signed distance functions, CSG by min/max).
* Steiner's formula for the volume of a convex body dilated by a ball (used
  for the volume of a rounded box).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jvortex.bodies.pose import quaternion_to_matrix

__all__ = [
    "Shape",
    "Circle",
    "Ball",
    "Ellipse",
    "Box",
    "RoundedRectangle",
    "Ellipsoid",
    "Cylinder",
    "Capsule",
    "Torus",
    "Polygon",
    "NACA",
    "FourierStar",
    "Union",
    "Intersection",
    "Difference",
    "Transformed",
    "rotation",
]


# ----------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------


def _pytree(*meta):
    """Register a frozen dataclass as a pytree: ``meta`` fields static, the others leaves.

    Equivalent to ``jax.tree_util.register_dataclass(cls, data_fields, meta)``
    (same children, auxiliary data and ``GetAttrKey`` key paths) except that
    unflattening fills the fields directly instead of calling ``cls(**fields)``:
    JAX rebuilds trees whose leaves are gradients, cotangents, zeros, batching
    specs or sentinels, and running the parameter checks of ``__post_init__``
    on those would reject e.g. ``jax.grad(f)(Circle(1.0))`` whenever
    ``df/dradius <= 0``.
    """

    def register(cls):
        names = [f.name for f in dataclasses.fields(cls)]
        data = tuple(n for n in names if n not in meta)
        keys = tuple(jax.tree_util.GetAttrKey(n) for n in data)

        def flatten_with_keys(obj):
            children = [(k, getattr(obj, n)) for k, n in zip(keys, data)]
            return children, tuple(getattr(obj, m) for m in meta)

        def flatten(obj):
            return [getattr(obj, n) for n in data], tuple(getattr(obj, m) for m in meta)

        def unflatten(aux, children):
            obj = object.__new__(cls)
            for n, v in zip(data, children):
                object.__setattr__(obj, n, v)
            for m, v in zip(meta, aux):
                object.__setattr__(obj, m, v)
            return obj

        jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
        return cls

    return register


def _is_tracer(v) -> bool:
    return isinstance(v, jax.core.Tracer)


def _concrete(*values) -> bool:
    """True when no value is a JAX tracer (so that it can be checked in numpy)."""
    return not any(_is_tracer(v) for v in jax.tree_util.tree_leaves(values))


def _fmt(v) -> str:
    """A short representation of a (possibly array) value for error messages."""
    if _is_tracer(v):
        return repr(v)
    try:
        arr = np.asarray(v)
    except Exception:  # pragma: no cover - exotic objects
        return repr(v)
    if arr.dtype.kind not in "biuf":
        return repr(v)
    if arr.ndim == 0:
        return repr(arr.item())
    if arr.size <= 12:
        return repr(arr.tolist())
    return f"<array shape={arr.shape} min={arr.min():.6g} max={arr.max():.6g}>"


def _as_array(v, name):
    """A float JAX array of ``v`` (tracers and float JAX arrays are kept as they are)."""
    if _is_tracer(v):
        return v
    if isinstance(v, jax.Array) and jnp.issubdtype(v.dtype, jnp.floating):
        return v
    try:
        arr = np.asarray(v)
    except Exception:
        arr = None
    if arr is None or arr.dtype.kind not in "iuf":
        raise ValueError(f"{name}={v!r}: must be a real number or an array of real numbers")
    if arr.dtype.kind == "f":
        return jnp.asarray(arr)
    return jnp.asarray(arr, dtype=jnp.result_type(float))


def _set(obj, name, value):
    object.__setattr__(obj, name, value)


def _check_positive(name, v):
    if _concrete(v):
        arr = np.asarray(v, dtype=float)
        if arr.size == 0 or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise ValueError(f"{name}={_fmt(v)}: must be finite and > 0")


def _check_finite(name, v):
    if _concrete(v):
        arr = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}={_fmt(v)}: must be finite")


def _check_int(name, v, minimum):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
        raise ValueError(f"{name}={v!r}: must be an integer >= {minimum}")


def _points(x, ndim, cls):
    """``x`` as an array of points with ``ndim`` coordinates on the last axis."""
    x = jnp.asarray(x)
    if x.ndim < 1 or x.shape[-1] != ndim:
        raise ValueError(f"x: shape {x.shape} is not (..., {ndim}) for the {ndim}-D shape {cls}")
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def _safe_norm(v, axis=-1):
    """``|v|`` along ``axis`` with a finite gradient (zero) at ``v = 0``."""
    s = jnp.sum(v * v, axis=axis)
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)


def _ball_volume(ndim, radius):
    """Volume of the ``ndim``-ball: pi^(d/2) / Gamma(d/2 + 1) r^d."""
    return math.pi ** (ndim / 2) / math.gamma(ndim / 2 + 1) * radius**ndim


def rotation(angle):
    r"""The 2x2 counter-clockwise rotation matrix :math:`R(\alpha) = [[c, -s], [s, c]]`.

    ``angle`` may be batched: the result has shape ``angle.shape + (2, 2)``.
    """
    angle = jnp.asarray(angle)
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([jnp.stack([c, -s], -1), jnp.stack([s, c], -1)], -2)


class Shape:
    """Base class of the shapes: ``phi = shape(x)``, ``shape.ndim``, ``shape.area()``.

    Subclasses are frozen dataclasses registered as pytrees; see the module
    docstring for the sign convention.
    """

    def __call__(self, x):  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def ndim(self) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    def area(self):  # pragma: no cover - abstract
        raise NotImplementedError(f"{type(self).__name__}.area() is not implemented")


# ----------------------------------------------------------------------------
# circle / ball
# ----------------------------------------------------------------------------


@_pytree()
@dataclasses.dataclass(frozen=True, eq=False)
class Circle(Shape):
    r"""Disc of radius :math:`r` centred at the origin (2-D).

    :math:`\phi(x) = r - |x|`; exact. ``area() = pi r^2``. The gradient with
    respect to ``x`` and ``radius`` is finite everywhere (zero w.r.t. ``x`` at
    the centre).
    """

    radius: Any

    def __post_init__(self):
        _set(self, "radius", _as_array(self.radius, "radius"))
        _check_positive("radius", self.radius)

    @property
    def ndim(self) -> int:
        return 2

    def __call__(self, x):
        x = _points(x, 2, "Circle")
        return self.radius - _safe_norm(x)

    def area(self):
        return jnp.pi * self.radius**2


@_pytree("ndim")
@dataclasses.dataclass(frozen=True, eq=False)
class Ball(Shape):
    r"""N-D ball of radius :math:`r` centred at the origin.

    :math:`\phi(x) = r - |x|`; exact. ``area()`` is the volume
    :math:`\pi^{d/2} r^d / \Gamma(d/2 + 1)`. ``ndim`` (default 3) is static.
    """

    radius: Any
    ndim: int = 3

    def __post_init__(self):
        _check_int("ndim", self.ndim, 1)
        _set(self, "radius", _as_array(self.radius, "radius"))
        _check_positive("radius", self.radius)

    def __call__(self, x):
        x = _points(x, self.ndim, f"Ball(ndim={self.ndim})")
        return self.radius - _safe_norm(x)

    def area(self):
        return _ball_volume(self.ndim, self.radius)


# ----------------------------------------------------------------------------
# rigid motion
# ----------------------------------------------------------------------------


@_pytree()
@dataclasses.dataclass(frozen=True, eq=False)
class Transformed(Shape):
    r"""A shape moved by a rigid motion: rotation by ``angle`` (2-D) or ``orientation`` (3-D), then translation by
    ``offset``.

    :math:`\phi(x) = \phi_{\rm shape}(R^T (x - x_0))` with :math:`x_0` = ``offset`` and :math:`R` the
    counter-clockwise rotation :math:`R(\alpha)` (:func:`rotation`) in 2-D, or in 3-D the rotation
    :math:`R(q)` of the unit quaternion ``orientation`` :math:`q = (w, x, y, z)`
    (:func:`jvortex.bodies.pose.quaternion_to_matrix`, normalised first; :func:`jvortex.bodies.pose.quaternion_from_axis_angle`
    builds one), a differentiable leaf. ``angle`` is 2-D only (a concrete zero, such as the default, is stored as
    ``None`` in 3-D); ``orientation`` 3-D only. A rigid motion keeps distances, so the result is exact where
    ``shape`` is, and ``area() = shape.area()``. The rotation product runs at ``precision=HIGHEST`` (no TF32 on
    GPUs).
    """

    shape: Any
    offset: Any
    angle: Any = 0.0
    orientation: Any = None

    def __post_init__(self):
        if not isinstance(self.shape, Shape):
            raise ValueError(f"shape={self.shape!r}: must be a jvortex.bodies.shapes shape")
        d = self.shape.ndim
        offset = _as_array(self.offset, "offset")
        if offset.ndim < 1 or offset.shape[-1] != d:
            raise ValueError(f"offset={_fmt(self.offset)}: must have {d} coordinates (shape (..., {d})) "
                             f"for the {d}-D shape {type(self.shape).__name__}")
        _check_finite("offset", offset)
        _set(self, "offset", offset)
        angle = self.angle
        if angle is not None:
            angle = _as_array(angle, "angle")
            _check_finite("angle", angle)
            if d != 2:
                if _concrete(angle) and np.all(np.asarray(angle) == 0):
                    angle = None
                else:
                    raise ValueError(f"angle={_fmt(self.angle)}: an angle rotates 2-D shapes; rotate the {d}-D "
                                     f"shape {type(self.shape).__name__} by orientation= (a unit quaternion)")
        _set(self, "angle", angle)
        q = self.orientation
        if q is not None:
            if d != 3:
                raise ValueError(f"orientation={_fmt(q)}: a quaternion orientation rotates 3-D shapes; rotate the "
                                 f"{d}-D shape {type(self.shape).__name__} by angle=")
            q = _as_array(q, "orientation")
            if q.ndim < 1 or q.shape[-1] != 4:
                raise ValueError(f"orientation={_fmt(self.orientation)}: must be a quaternion (w, x, y, z), "
                                 "shape (..., 4)")
            _check_finite("orientation", q)
            if _concrete(q) and np.any(np.linalg.norm(np.asarray(q, dtype=float), axis=-1) == 0):
                raise ValueError(f"orientation={_fmt(self.orientation)}: a zero quaternion is no rotation; allowed: "
                                 "any non-zero quaternion (normalised when used)")
        _set(self, "orientation", q)

    @property
    def ndim(self) -> int:
        return self.shape.ndim

    def to_body(self, x):
        """World-frame points ``x`` in the body frame of ``shape``: :math:`R^T (x - x_0)`."""
        x = _points(x, self.ndim, "Transformed")
        y = x - self.offset
        if self.angle is not None:
            y = jnp.einsum("...i,...ij->...j", y, rotation(self.angle), precision=jax.lax.Precision.HIGHEST)  # no TF32
        if self.orientation is not None:
            R = quaternion_to_matrix(self.orientation).astype(y.dtype)
            y = jnp.einsum("...i,...ij->...j", y, R, precision=jax.lax.Precision.HIGHEST)
        return y

    def __call__(self, x):
        return self.shape(self.to_body(x))

    def area(self):
        return self.shape.area()


# ----------------------------------------------------------------------------
# ellipse
# ----------------------------------------------------------------------------

_ELLIPSE_BISECTIONS = 64


@jax.jit
def _ellipse_sdf(x, a, b):
    """Signed distance to the ellipse (x/a)^2 + (y/b)^2 = 1 (positive inside)."""
    qx, qy = x[..., 0], x[..., 1]
    sg = jax.lax.stop_gradient
    # 1. The closest point in the first quadrant for (|qx|, |qy|), found by
    #    bisection on its parametric angle th in [0, pi/2]: the stationarity
    #    condition h(th) = d/dth |p(th) - q|^2 / 2 = 0 with p = (a cos, b sin),
    #        h(th) = (b^2 - a^2) sin cos + a X sin - b Y cos,
    #    has h(0) = -b Y <= 0 <= a X = h(pi/2), and a single sign change from
    #    - to + (the minimum; Eberly) -- also on the axes and at the centre.
    X, Y, A, B = sg(jnp.abs(qx)), sg(jnp.abs(qy)), sg(a), sg(b)
    X, Y = jnp.broadcast_arrays(X, Y)
    lo = jnp.zeros_like(X)
    hi = jnp.full_like(X, 0.5 * jnp.pi)

    def bisect(_, bounds):
        lo, hi = bounds
        mid = 0.5 * (lo + hi)
        s, c = jnp.sin(mid), jnp.cos(mid)
        neg = (B * B - A * A) * s * c + A * X * s - B * Y * c < 0
        return jnp.where(neg, mid, lo), jnp.where(neg, hi, mid)

    lo, hi = jax.lax.fori_loop(0, _ELLIPSE_BISECTIONS, bisect, (lo, hi))
    th = 0.5 * (lo + hi)
    # 2. Back to the quadrant of q: the full parametric angle T0 (no gradient).
    sx = jnp.where(sg(qx) < 0, -1.0, 1.0)
    sy = jnp.where(sg(qy) < 0, -1.0, 1.0)
    T0 = jnp.arctan2(sy * jnp.sin(th), sx * jnp.cos(th))
    # 3. A zero-valued Newton correction that carries the derivative of the
    #    root by the implicit function theorem (dT = -dH / H'), so that second
    #    derivatives (e.g. d(grad phi)/da) are right too. First derivatives of
    #    phi are exact without it (envelope theorem: dD/dT = 0 at T0).
    s0, c0 = jnp.sin(T0), jnp.cos(T0)
    H = (b * b - a * a) * s0 * c0 + a * qx * s0 - b * qy * c0
    dH = (b * b - a * a) * (c0 * c0 - s0 * s0) + a * qx * c0 + b * qy * s0
    scale = sg(a * a + b * b + a * jnp.abs(qx) + b * jnp.abs(qy))
    ok = jnp.abs(sg(dH)) > 100 * jnp.finfo(dH.dtype).eps * scale
    corr = -H / jnp.where(ok, dH, 1.0)
    corr = jnp.where(ok, corr - sg(corr), 0.0)
    T = T0 + corr
    d = _safe_norm(jnp.stack([qx - a * jnp.cos(T), qy - b * jnp.sin(T)], -1))
    inside = (sg(qx) / sg(a)) ** 2 + (sg(qy) / sg(b)) ** 2 < 1
    return jnp.where(inside, d, -d)


@_pytree()
@dataclasses.dataclass(frozen=True, eq=False)
class Ellipse(Shape):
    r"""Ellipse with semi-axes ``a`` (along x) and ``b`` (along y), centred at the origin.

    :math:`\phi(q) = \pm\min_\theta |q - (a\cos\theta, b\sin\theta)|`, + inside
    :math:`(x/a)^2 + (y/b)^2 < 1`: the true Euclidean distance, not an
    algebraic approximation. The closest point is found in the quadrant of
    :math:`q` (Eberly) by 64 bisections of its parametric angle on the
    stationarity condition
    :math:`h(\theta) = (b^2-a^2)\sin\theta\cos\theta + a|x|\sin\theta - b|y|\cos\theta = 0`
    (robust on the axes, at the centre and for any eccentricity; a fixed
    number of steps, so it is jit/vmap friendly); accurate to ~1e-15 relative
    to ``max(a, b, |q|)`` in float64. Derivatives w.r.t. ``x``, ``a`` and ``b``
    are exact (envelope theorem, plus an implicit-function Newton term for
    second derivatives) instead of being differentiated through the bisection.
    ``area() = pi a b``.
    """

    a: Any
    b: Any

    def __post_init__(self):
        for name in ("a", "b"):
            _set(self, name, _as_array(getattr(self, name), name))
            _check_positive(name, getattr(self, name))

    @property
    def ndim(self) -> int:
        return 2

    def __call__(self, x):
        x = _points(x, 2, "Ellipse")
        return _ellipse_sdf(x, self.a, self.b)

    def area(self):
        return jnp.pi * self.a * self.b


# ----------------------------------------------------------------------------
# box
# ----------------------------------------------------------------------------


@_pytree()
@dataclasses.dataclass(frozen=True, eq=False)
class Box(Shape):
    r"""N-D axis-aligned box with half widths :math:`h` and corners rounded by ``radius`` :math:`r`.

    The solid is the set of points within :math:`r` of the inner box with half
    widths :math:`h - r` (so the outer extent is :math:`\pm h`;
    :math:`0 \le r \le \min h`). With :math:`q = |x| - (h - r)`,

    .. math:: \phi(x) = r - \big|\max(q, 0)\big| - \min\big(\max_i q_i, 0\big),

    exact inside and outside (a convex body dilated by a ball has the
    signed distance of the body shifted by :math:`r`). ``area()`` is the
    volume by Steiner's formula
    :math:`\sum_k \omega_k r^k e_{d-k}(2(h - r))` (:math:`\omega_k` the volume
    of the unit k-ball, :math:`e_j` the elementary symmetric polynomials); in
    2-D :math:`L_1 L_2 + 2 r (L_1 + L_2) + \pi r^2`.
    """

    half_widths: Any
    radius: Any = 0.0

    def __post_init__(self):
        h = _as_array(self.half_widths, "half_widths")
        if h.ndim < 1 or h.shape[-1] < 1:
            raise ValueError(f"half_widths={_fmt(self.half_widths)}: must be a sequence of one half width per axis")
        _check_positive("half_widths", h)
        r = _as_array(self.radius, "radius")
        if _concrete(h, r):
            rr = np.asarray(r, dtype=float)
            hmin = np.min(np.asarray(h, dtype=float), axis=-1)
            if not np.all(np.isfinite(rr)) or np.any(rr < 0) or np.any(rr > hmin):
                raise ValueError(f"radius={_fmt(self.radius)}: the rounding radius must be finite, >= 0 and "
                                 f"<= the smallest half width ({_fmt(hmin)})")
        _set(self, "half_widths", h)
        _set(self, "radius", r)

    @property
    def ndim(self) -> int:
        return self.half_widths.shape[-1]

    def __call__(self, x):
        x = _points(x, self.ndim, type(self).__name__)
        r = jnp.asarray(self.radius)[..., None]
        q = jnp.abs(x) - (self.half_widths - r)
        outside = _safe_norm(jnp.maximum(q, 0.0))
        inside = jnp.minimum(jnp.max(q, axis=-1), 0.0)
        return self.radius - outside - inside

    def area(self):
        r = jnp.asarray(self.radius)
        lengths = 2.0 * (self.half_widths - r[..., None])
        # e_j(L) = coefficient of z^j in prod_i (1 + L_i z)
        e = [jnp.ones_like(r)] + [jnp.zeros_like(r)] * self.ndim
        for i in range(self.ndim):
            li = lengths[..., i]
            e = [e[0]] + [e[j] + li * e[j - 1] for j in range(1, self.ndim + 1)]
        return sum(_ball_volume(k, 1.0) * r**k * e[self.ndim - k] for k in range(self.ndim + 1))


@_pytree()
@dataclasses.dataclass(frozen=True, eq=False)
class RoundedRectangle(Box):
    r"""2-D :class:`Box` with rounded corners: half widths :math:`(h_x, h_y)`, corner radius :math:`r`.

    The points within :math:`r` of the rectangle :math:`|x| \le h_x - r,
    |y| \le h_y - r`; the same exact SDF as :class:`Box`; ``area() =
    L_x L_y + 2 r (L_x + L_y) + pi r^2`` with :math:`L = 2(h - r)`.
    """

    half_widths: Any
    radius: Any

    def __post_init__(self):
        h = np.shape(self.half_widths)
        if len(h) < 1 or h[-1] != 2:
            raise ValueError(f"half_widths={_fmt(self.half_widths)}: a RoundedRectangle needs 2 half widths "
                             "(use Box for other dimensions)")
        super().__post_init__()


# ----------------------------------------------------------------------------
# 3-D primitives
# ----------------------------------------------------------------------------

_ELLIPSOID_BISECTIONS = 96


@jax.jit
def _ellipsoid_sdf(x, axes):
    r"""Signed distance to the ellipsoid :math:`\sum_i (x_i/a_i)^2 = 1` (positive inside), ``axes`` ``(3,)``."""
    sg = jax.lax.stop_gradient
    q = sg(jnp.abs(x))
    a = sg(axes)
    # 1. The closest point of the first octant, y_i = a_i^2 q_i / (t + a_i^2), where t solves
    #    F(t) = sum_i (a_i q_i / (t + a_i^2))^2 - 1 = 0 (Eberly): F decreases on t > -min a^2, F(a_max |q|) <= 0.
    #    If F stays <= 0 down to -min a^2 (q on the plane of the shortest axis, inside, far from the centre of
    #    the section), the closest point leaves that plane: t = -min a^2 and its component along that axis from the
    #    surface equation.
    k = jnp.argmin(a)
    amin2 = a[k] ** 2
    lo = jnp.full(q.shape[:-1], -amin2)
    hi = jnp.max(a) * jnp.sqrt(jnp.sum(q * q, axis=-1))

    def F(t):
        return jnp.sum((a * q / (t[..., None] + a * a)) ** 2, axis=-1) - 1.0

    def bisect(_, bounds):
        lo, hi = bounds
        mid = 0.5 * (lo + hi)
        pos = F(mid) > 0
        return jnp.where(pos, mid, lo), jnp.where(pos, hi, mid)

    lo, hi = jax.lax.fori_loop(0, _ELLIPSOID_BISECTIONS, bisect, (lo, hi))
    t = 0.5 * (lo + hi)
    den = t[..., None] + a * a
    safe = jnp.where(den > 0, den, 1.0)
    y = jnp.where(den > 0, a * a * q / safe, 0.0)
    # the degenerate branch: along the shortest axis the component that puts y on the surface
    rest = 1.0 - jnp.sum(jnp.where(jnp.arange(3) == k, 0.0, (y / a) ** 2), axis=-1)
    yk = a[k] * jnp.sqrt(jnp.maximum(rest, 0.0))
    degenerate = jnp.take(den, k, axis=-1) <= 10 * jnp.finfo(q.dtype).eps * amin2
    y = jnp.where((jnp.arange(3) == k) & degenerate[..., None], yk[..., None], y)
    # 2. The closest point as a direction u on the unit sphere (y = a u), back in the octant of x: with u fixed the
    #    point a u stays on the surface for any a, so the distance's first derivatives in x and a are exact
    #    (envelope theorem) without differentiating the bisection.
    u = y / a
    u = u / _safe_norm(u)[..., None]
    u = jnp.where(sg(x) < 0, -u, u)
    d = _safe_norm(x - axes * u)
    inside = jnp.sum((sg(x) / a) ** 2, axis=-1) < 1
    return jnp.where(inside, d, -d)


@_pytree()
@dataclasses.dataclass(frozen=True, eq=False)
class Ellipsoid(Shape):
    r"""Ellipsoid with semi-axes :math:`(a, b, c)` along x, y, z, centred at the origin (3-D).

    :math:`\phi(q) = \pm\min_{y \in \partial E}|q - y|`, + inside :math:`\sum (q_i/a_i)^2 < 1`: the true
    Euclidean distance. The closest point in the octant of :math:`q` is
    :math:`y_i = a_i^2 q_i/(t + a_i^2)` with :math:`t` the root of
    :math:`\sum_i (a_i q_i/(t + a_i^2))^2 = 1` on :math:`t > -\min a_i^2` (Eberly), found by 96 bisections (a
    fixed count: jit/vmap friendly), with the degenerate case of a point on the plane of the shortest axis
    handled. First derivatives w.r.t. ``x`` and the semi-axes are exact (the closest point held as a direction
    on the unit sphere, envelope theorem). ``area()`` is the volume :math:`\tfrac43\pi abc`.
    """

    semi_axes: Any

    def __post_init__(self):
        s = _as_array(self.semi_axes, "semi_axes")
        if s.ndim < 1 or s.shape[-1] != 3:
            raise ValueError(f"semi_axes={_fmt(self.semi_axes)}: an Ellipsoid needs 3 semi-axes (a, b, c)")
        _check_positive("semi_axes", s)
        _set(self, "semi_axes", s)

    @property
    def ndim(self) -> int:
        return 3

    def __call__(self, x):
        x = _points(x, 3, "Ellipsoid")
        return _ellipsoid_sdf(x, self.semi_axes.astype(x.dtype))

    def area(self):
        return 4.0 / 3.0 * jnp.pi * jnp.prod(self.semi_axes, axis=-1)


@_pytree()
@dataclasses.dataclass(frozen=True, eq=False)
class Cylinder(Shape):
    r"""Finite circular cylinder of radius :math:`r` and half length :math:`L` along z, centred at the origin (3-D).

    With :math:`q = (\sqrt{x^2 + y^2} - r,\ |z| - L)`:
    :math:`\phi = -|\max(q, 0)| - \min(\max(q_1, q_2), 0)` (the 2-D box distance in the meridian half plane):
    exact inside and outside, the rims included. ``area()`` is the volume :math:`2\pi r^2 L`.
    """

    radius: Any
    half_length: Any

    def __post_init__(self):
        for name in ("radius", "half_length"):
            _set(self, name, _as_array(getattr(self, name), name))
            _check_positive(name, getattr(self, name))

    @property
    def ndim(self) -> int:
        return 3

    def __call__(self, x):
        x = _points(x, 3, "Cylinder")
        q = jnp.stack([_safe_norm(x[..., :2]) - self.radius, jnp.abs(x[..., 2]) - self.half_length], -1)
        return -_safe_norm(jnp.maximum(q, 0.0)) - jnp.minimum(jnp.max(q, axis=-1), 0.0)

    def area(self):
        return 2.0 * jnp.pi * self.radius**2 * self.half_length


@_pytree()
@dataclasses.dataclass(frozen=True, eq=False)
class Capsule(Shape):
    r"""Capsule: the points within :math:`r` of the segment :math:`|z| \le L` on the z axis (3-D).

    :math:`\phi = r - |x - \mathrm{clip}(z, -L, L)\,e_z|`; exact. ``area()`` is the volume
    :math:`2\pi r^2 L + \tfrac43\pi r^3`.
    """

    radius: Any
    half_length: Any

    def __post_init__(self):
        _set(self, "radius", _as_array(self.radius, "radius"))
        _check_positive("radius", self.radius)
        L = _as_array(self.half_length, "half_length")
        if _concrete(L) and (not np.all(np.isfinite(np.asarray(L))) or np.any(np.asarray(L) < 0)):
            raise ValueError(f"half_length={_fmt(self.half_length)}: must be finite and >= 0 (0: a ball)")
        _set(self, "half_length", L)

    @property
    def ndim(self) -> int:
        return 3

    def __call__(self, x):
        x = _points(x, 3, "Capsule")
        z = jnp.clip(x[..., 2], -self.half_length, self.half_length)
        return self.radius - _safe_norm(jnp.stack([x[..., 0], x[..., 1], x[..., 2] - z], -1))

    def area(self):
        return 2.0 * jnp.pi * self.radius**2 * self.half_length + 4.0 / 3.0 * jnp.pi * self.radius**3


@_pytree()
@dataclasses.dataclass(frozen=True, eq=False)
class Torus(Shape):
    r"""Torus about the z axis: tube radius :math:`r` around the circle of radius :math:`R` in the plane z = 0 (3-D).

    :math:`\phi = r - |(\sqrt{x^2 + y^2} - R,\ z)|`; exact (:math:`0 < r < R`: a ring torus). ``area()`` is the
    volume :math:`2\pi^2 R r^2`.
    """

    major_radius: Any
    minor_radius: Any

    def __post_init__(self):
        for name in ("major_radius", "minor_radius"):
            _set(self, name, _as_array(getattr(self, name), name))
            _check_positive(name, getattr(self, name))
        if _concrete(self.major_radius, self.minor_radius) and np.any(
                np.asarray(self.minor_radius) >= np.asarray(self.major_radius)):
            raise ValueError(f"minor_radius={_fmt(self.minor_radius)}: must be below major_radius="
                             f"{_fmt(self.major_radius)} (a ring torus)")

    @property
    def ndim(self) -> int:
        return 3

    def __call__(self, x):
        x = _points(x, 3, "Torus")
        rho = _safe_norm(x[..., :2]) - self.major_radius
        return self.minor_radius - _safe_norm(jnp.stack([rho, x[..., 2]], -1))

    def area(self):
        return 2.0 * jnp.pi**2 * self.major_radius * self.minor_radius**2


# ----------------------------------------------------------------------------
# polygons
# ----------------------------------------------------------------------------

_POLYGON_CHUNK = 1 << 22  # point-edge pairs evaluated at once (memory bound)


def _polygon_nearest_and_inside(p, a, e, ee):
    """For points ``p`` (m, 2): the index of the nearest edge and the crossing-number parity.

    Written on (m, n) point-edge arrays with the coordinates split, which XLA
    fuses into a few passes (about 4x faster on CPU than a ``vmap`` over points).
    """
    wx = p[:, None, 0] - a[None, :, 0]
    wy = p[:, None, 1] - a[None, :, 1]
    t = jnp.clip((wx * e[:, 0] + wy * e[:, 1]) / ee, 0.0, 1.0)
    dx, dy = wx - t * e[:, 0], wy - t * e[:, 1]
    idx = jnp.argmin(dx * dx + dy * dy, axis=1)
    ay, by = a[:, 1], jnp.roll(a[:, 1], -1)  # the next vertex exactly: in float32 a + (b - a) != b
    straddles = (ay > p[:, None, 1]) != (by > p[:, None, 1])
    x_cross = a[:, 0] + (p[:, None, 1] - ay) * e[:, 0] / jnp.where(straddles, e[:, 1], 1.0)
    crossings = jnp.sum(straddles & (p[:, None, 0] < x_cross), axis=1)
    return idx, crossings % 2 == 1


def _polygon_sdf(x, vertices):
    """Signed distance to the closed polygon through ``vertices`` (n, 2), + inside."""
    return _polygon_sdf_chunked(x, vertices, chunk=_POLYGON_CHUNK)


@functools.partial(jax.jit, static_argnames="chunk")
def _polygon_sdf_chunked(x, vertices, chunk):
    sg = jax.lax.stop_gradient
    batch = x.shape[:-1]
    pts = x.reshape(-1, 2)
    n = vertices.shape[0]
    # Nearest edge and inside/outside: no gradient, O(points x edges) work,
    # in chunks of at most _POLYGON_CHUNK point-edge pairs.
    va = sg(vertices)
    ea = jnp.roll(va, -1, axis=0) - va
    ee = jnp.sum(ea * ea, -1)
    ee = jnp.where(ee > 0, ee, 1.0)
    find = lambda p: _polygon_nearest_and_inside(p, va, ea, ee)  # noqa: E731
    ps = sg(pts)
    m = ps.shape[0]
    if m * n <= chunk:
        idx, inside = find(ps)
    else:
        size = max(1, chunk // n)
        pad = (-m) % size
        blocks = jnp.pad(ps, ((0, pad), (0, 0))).reshape(-1, size, 2)
        idx, inside = jax.lax.map(find, blocks)
        idx, inside = idx.reshape(-1)[:m], inside.reshape(-1)[:m]
    # Distance to that edge, differentiable w.r.t. the points and the vertices.
    a = vertices[idx]
    e = vertices[(idx + 1) % n] - a
    w = pts - a
    ee = jnp.sum(e * e, -1)
    t = jnp.clip(jnp.sum(w * e, -1) / jnp.where(ee > 0, ee, 1.0), 0.0, 1.0)
    d = _safe_norm(w - t[:, None] * e)
    return jnp.where(inside, d, -d).reshape(batch)


def _shoelace(vertices):
    v = vertices
    w = jnp.roll(v, -1, axis=-2)
    return 0.5 * jnp.sum(v[..., 0] * w[..., 1] - w[..., 0] * v[..., 1], axis=-1)


def _polygon_problems(v):
    """Why the closed polygon through ``v`` (n, 2), a numpy array, is not simple ('' when it is)."""
    n = v.shape[0]
    w = np.roll(v, -1, axis=0)
    e = w - v
    scale = max(float(np.ptp(v, axis=0).max()), np.finfo(float).tiny)
    if np.any(np.sum(e * e, -1) <= (1e-14 * scale) ** 2):
        i = int(np.argmin(np.sum(e * e, -1)))
        return f"vertices {i} and {(i + 1) % n} coincide (zero-length edge)"
    area = 0.5 * np.sum(v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1])
    if abs(area) <= 1e-12 * scale**2:
        return f"the polygon has zero area ({area:.3g})"
    # consecutive edges folding back onto each other (collinear, opposite directions)
    e_next = np.roll(e, -1, axis=0)
    cross = e[:, 0] * e_next[:, 1] - e[:, 1] * e_next[:, 0]
    dot = np.sum(e * e_next, -1)
    fold = (np.abs(cross) <= 1e-14 * scale**2) & (dot < 0)
    if np.any(fold):
        i = int(np.argmax(fold))
        return f"edges {i} and {(i + 1) % n} fold back onto each other at vertex {(i + 1) % n}"

    # O[i, k]: side of vertex k relative to the line of edge i (sign of the cross product)
    O = np.sign(e[:, None, 0] * (v[None, :, 1] - v[:, None, 1]) - e[:, None, 1] * (v[None, :, 0] - v[:, None, 0]))
    O_next = np.roll(O, -1, axis=1)  # side of vertex k + 1, the end of edge k
    lo, hi = np.minimum(v, w), np.maximum(v, w)
    boxes = np.all((lo[:, None] <= hi[None, :]) & (lo[None, :] <= hi[:, None]), axis=-1)
    # edges i and j intersect when each one's end points are not strictly on one side of the other
    hit = (O * O_next <= 0) & (O.T * O_next.T <= 0) & boxes
    hit = np.triu(hit, k=2)
    hit[0, n - 1] = False  # edges 0 and n-1 are adjacent
    if np.any(hit):
        i, j = np.argwhere(hit)[0]
        return f"edges {i} and {j} intersect (the polygon is not simple)"
    return ""


@_pytree()
@dataclasses.dataclass(frozen=True, eq=False)
class Polygon(Shape):
    r"""Simple polygon through ``vertices`` (n, 2), n >= 3, in either orientation.

    :math:`\phi(x) = \pm\min_i \operatorname{dist}(x, [v_i, v_{i+1}])`, exact;
    the sign (+ inside) from the crossing-number rule (a ray towards +x
    crosses the boundary an odd number of times), written with array
    operations only. The nearest edge is found without gradient (in chunks,
    O(points x edges) work); the distance to it is differentiable w.r.t. the
    points and the vertices. ``area()`` is the shoelace formula
    :math:`\tfrac12|\sum_i x_i y_{i+1} - x_{i+1} y_i|`.

    Concrete vertices are checked: at least 3, finite, no zero-length edge,
    nonzero area, and no two edges touching except consecutive ones at their
    shared vertex (every pair of non-adjacent edges is tested).
    """

    vertices: Any

    def __post_init__(self):
        v = _as_array(self.vertices, "vertices")
        if v.ndim < 2 or v.shape[-1] != 2:
            raise ValueError(f"vertices: shape {np.shape(self.vertices)} must be (n, 2)")
        if v.shape[-2] < 3:
            raise ValueError(f"vertices={_fmt(self.vertices)}: a polygon needs at least 3 vertices, got {v.shape[-2]}")
        _check_finite("vertices", v)
        if _concrete(v):
            for k, poly in enumerate(np.asarray(v, dtype=float).reshape(-1, v.shape[-2], 2)):
                problem = _polygon_problems(poly)
                if problem:
                    which = f" (polygon {k} of the batch)" if v.ndim > 2 else ""
                    raise ValueError(f"vertices={_fmt(poly)}{which}: {problem}; "
                                     "allowed: a simple polygon with >= 3 vertices and nonzero area")
        _set(self, "vertices", v)

    @property
    def ndim(self) -> int:
        return 2

    def __call__(self, x):
        x = _points(x, 2, "Polygon")
        return _polygon_sdf(x, self.vertices)

    def area(self):
        return jnp.abs(_shoelace(self.vertices))


# NACA 4-digit thickness coefficients, closed trailing edge (last -0.1036 instead of -0.1015).
_NACA_COEFFS = (0.2969, -0.1260, -0.3516, 0.2843, -0.1036)
# as Python floats, not numpy arrays: JAX (0.10) caches the float32 constant it makes of a numpy array captured by a
# traced function and reuses it after jax_enable_x64 is switched on, which breaks the float64 trace
_NACA_GAUSS = tuple(tuple(float(v) for v in a) for a in np.polynomial.legendre.leggauss(48))


def _naca_thickness(s, t):
    """Half thickness y_t / c at x / c = s**2 (chord-normalised; s = sqrt(x/c) >= 0)."""
    a0, a1, a2, a3, a4 = _NACA_COEFFS
    s2 = s * s
    return 5.0 * t * (a0 * s + s2 * (a1 + s2 * (a2 + s2 * (a3 + s2 * a4))))


def _naca_camber(u, m, p, fore):
    """Mean line y_c / c and slope dy_c/dx at x / c = u (fore: u < p)."""
    if fore is None:
        f = u < p
        yc = jnp.where(f, m / p**2 * (2 * p * u - u * u), m / (1 - p) ** 2 * (1 - 2 * p + 2 * p * u - u * u))
        dyc = jnp.where(f, 2 * m / p**2 * (p - u), 2 * m / (1 - p) ** 2 * (p - u))
        return yc, dyc
    k = m / p**2 if fore else m / (1 - p) ** 2
    yc = k * (2 * p * u - u * u) if fore else k * (1 - 2 * p + 2 * p * u - u * u)
    return yc, 2 * k * (p - u)


@functools.partial(jax.jit, static_argnames="n")
def _naca_surfaces(t, m, p, c, n):
    """Upper and lower surfaces at n cosine-spaced stations, each (n, 2), leading to trailing edge."""
    beta = np.linspace(0.0, np.pi, n)
    u = 0.5 * (1.0 - np.cos(beta))
    u[-1] = 1.0
    yt = _naca_thickness(np.sqrt(u), t)
    yc, dyc = _naca_camber(u, m, p, None)
    norm = jnp.sqrt(1.0 + dyc * dyc)
    sin, cos = dyc / norm, 1.0 / norm
    upper = c * jnp.stack([u - yt * sin, yc + yt * cos], -1)
    lower = c * jnp.stack([u + yt * sin, yc - yt * cos], -1)
    return upper, lower


@functools.partial(jax.jit, static_argnames="n")
def _naca_boundary(t, m, p, c, n):
    """The closed polygon (2n - 2, 2): upper surface from the trailing edge, then the lower one."""
    upper, lower = _naca_surfaces(t, m, p, c, n)
    return jnp.concatenate([upper[::-1], lower[1:-1]], axis=0)


@_pytree("n_samples")
@dataclasses.dataclass(frozen=True, eq=False)
class NACA(Shape):
    r"""NACA 4-digit airfoil: leading edge at the origin, chord :math:`c` along +x.

    Abbott & von Doenhoff (1959), with :math:`u = x/c`, thickness :math:`t`,
    camber :math:`m`, camber position :math:`p`:

    .. math::
        y_t/c = 5t\,(0.2969\sqrt u - 0.1260u - 0.3516u^2 + 0.2843u^3 - 0.1036u^4)

        y_c/c = \frac{m}{p^2}(2pu - u^2)\ (u < p), \qquad
        \frac{m}{(1-p)^2}\big((1-2p) + 2pu - u^2\big)\ (u \ge p)

    (the closed-trailing-edge variant, coefficient -0.1036), and the surfaces
    :math:`(x \mp y_t\sin\theta, y_c \pm y_t\cos\theta)`,
    :math:`\tan\theta = dy_c/dx`.

    The SDF is the exact signed distance to the polygon through ``n_samples``
    cosine-spaced stations per surface (:math:`u = (1-\cos\beta)/2`,
    :math:`\beta` uniform in :math:`[0, \pi]`; 2 ``n_samples`` - 2 vertices),
    so ``thickness``, ``camber``, ``camber_position`` and ``chord`` stay
    differentiable leaves. Its error against the smooth airfoil is the chord
    sagitta, :math:`O(n^{-2})` and largest at the leading edge, where the
    radius of curvature is :math:`1.1019\,t^2 c` and the first edges are
    :math:`\approx 0.74\,t\,c\,\pi/(n-1)` long: :math:`\max|\Delta\phi| \approx
    (\pi/(n-1))^2 c / 16`, independent of the thickness; measured
    :math:`3.9\times10^{-6}\,c` at the default ``n_samples=400`` and
    :math:`6.3\times10^{-5}\,c` at 100 (NACA 0012 and 2412).
    ``area()`` is the exact area of the smooth airfoil,
    :math:`2c^2\int_0^1 y_t\sqrt{1 + y_c'^2}\,du`, by Gauss-Legendre
    quadrature in :math:`\sqrt u` (to rounding); the sampled polygon's area is
    smaller by :math:`O(n^{-2})`.

    Checked: ``0 < thickness <= 0.4``, ``0 <= camber < 0.1``,
    ``0 < camber_position < 1``, ``chord > 0``, ``n_samples >= 3``, and that
    the sampled polygon is simple (thick, strongly cambered sections with the
    camber near an end have crossing surfaces); the last check is O(n^2),
    about 50 ms at ``n_samples=400``.
    """

    thickness: Any
    camber: Any = 0.0
    camber_position: Any = 0.4
    chord: Any = 1.0
    n_samples: int = 400

    def __post_init__(self):
        _check_int("n_samples", self.n_samples, 3)
        ranges = {
            "thickness": (lambda v: (v > 0) & (v <= 0.4), "in (0, 0.4]"),
            "camber": (lambda v: (v >= 0) & (v < 0.1), "in [0, 0.1)"),
            "camber_position": (lambda v: (v > 0) & (v < 1), "in (0, 1)"),
            "chord": (lambda v: v > 0, "> 0"),
        }
        for name, (ok, allowed) in ranges.items():
            v = _as_array(getattr(self, name), name)
            if _concrete(v):
                arr = np.asarray(v)  # in the leaf's precision: in float32, 0.4 rounds up and must still pass "<= 0.4"
                if not np.all(np.isfinite(arr)) or not np.all(ok(arr)):
                    raise ValueError(f"{name}={_fmt(getattr(self, name))}: must be finite and {allowed}")
            _set(self, name, v)
        leaves = (self.thickness, self.camber, self.camber_position, self.chord)
        if _concrete(leaves):
            arrays = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in leaves))
            for t, m, p, c in zip(*(a.reshape(-1) for a in arrays)):
                problem = _polygon_problems(np.asarray(_naca_boundary(t, m, p, c, self.n_samples)))
                if problem:
                    raise ValueError(f"thickness={t!r}, camber={m!r}, camber_position={p!r}: the sampled "
                                     f"surfaces are not a simple polygon ({problem}); allowed: parameters whose "
                                     "upper and lower surfaces do not cross (lower the thickness or the camber)")

    @classmethod
    def from_digits(cls, digits: str, chord=1.0, n_samples: int = 400) -> "NACA":
        """The airfoil NACA ``MPTT``: camber M/100, position P/10, thickness TT/100 (e.g. ``"2412"``)."""
        if not (isinstance(digits, str) and len(digits) == 4 and digits.isdigit() and digits.isascii()):
            raise ValueError(f"digits={digits!r}: must be a 4-digit string such as '0012' or '2412'")
        m, p, t = int(digits[0]) / 100, int(digits[1]) / 10, int(digits[2:]) / 100
        if m == 0:
            p = 0.4  # symmetric: the camber position does not matter
        elif p == 0:
            raise ValueError(f"digits={digits!r}: a cambered airfoil (M={digits[0]}) needs a camber position P in 1-9")
        return cls(t, m, p, chord, n_samples)

    @property
    def ndim(self) -> int:
        return 2

    def surfaces(self):
        """Upper and lower surface points, each (n_samples, 2), from the leading to the trailing edge."""
        return _naca_surfaces(self.thickness, self.camber, self.camber_position, self.chord, self.n_samples)

    def boundary_points(self):
        """The polygon vertices (2 n_samples - 2, 2), counter-clockwise from the trailing edge."""
        return _naca_boundary(self.thickness, self.camber, self.camber_position, self.chord, self.n_samples)

    def __call__(self, x):
        x = _points(x, 2, "NACA")
        return _polygon_sdf(x, self.boundary_points())

    def area(self):
        return _naca_area(self.thickness, self.camber, self.camber_position, self.chord)


@jax.jit
def _naca_area(t, m, p, c):
    """2 c^2 int_0^1 y_t sqrt(1 + y_c'^2) du, Gauss-Legendre in s = sqrt(u) on [0, sqrt(p)] and [sqrt(p), 1]."""
    xi, wq = (jnp.asarray(a) for a in _NACA_GAUSS)
    sp = jnp.sqrt(p)
    total = 0.0
    for lo, hi, fore in ((0.0, sp, True), (sp, 1.0, False)):
        s = lo + (hi - lo) * 0.5 * (1.0 + xi)
        _, dyc = _naca_camber(s * s, m, p, fore)
        f = 2.0 * _naca_thickness(s, t) * jnp.sqrt(1.0 + dyc * dyc) * 2.0 * s
        total = total + 0.5 * (hi - lo) * jnp.sum(wq * f)
    return c * c * total


def _star_relative_radius(a, b, n):
    """r(theta_j) / r0 at theta_j = 2 pi j / n (numpy or JAX coefficients, batched on leading axes)."""
    th = 2.0 * np.pi * np.arange(n) / n
    k = np.arange(1, np.shape(a)[-1] + 1)
    c, s = np.cos(np.outer(k, th)), np.sin(np.outer(k, th))
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray):  # the host-side check of the constructor
        return 1.0 + a @ c + b @ s
    hi = jax.lax.Precision.HIGHEST  # a level-set product: full float32 on GPUs, no TF32
    return 1.0 + jnp.matmul(a, c, precision=hi) + jnp.matmul(b, s, precision=hi)


@functools.partial(jax.jit, static_argnames="n")
def _star_boundary(r0, a, b, n):
    th = 2.0 * np.pi * np.arange(n) / n
    r = jnp.asarray(r0)[..., None] * _star_relative_radius(a, b, n)
    return r[..., None] * np.stack([np.cos(th), np.sin(th)], -1)


@_pytree("n_samples")
@dataclasses.dataclass(frozen=True, eq=False)
class FourierStar(Shape):
    r"""Star-shaped body with a Fourier-series radius (2-D), centred at the origin.

    .. math:: r(\theta) = r_0\Big(1 + \sum_{k=1}^K a_k\cos k\theta + b_k\sin k\theta\Big)

    The SDF is the exact signed distance to the polygon through the
    ``n_samples`` boundary points at :math:`\theta_j = 2\pi j/n` (``r0``,
    ``a``, ``b`` stay differentiable leaves). Its error against the smooth
    curve is bounded by the chord sagitta
    :math:`\tfrac18(2\pi/n)^2\max_\theta|P''(\theta)|` with
    :math:`P = r(\cos\theta, \sin\theta)`,
    :math:`|P''| \le r_0\,(1 + \sum_k (1+k)^2(|a_k| + |b_k|))`: that is
    :math:`O((2\pi/n)^2 r_0)`. ``area()`` is the exact area of the smooth
    curve, :math:`\pi r_0^2 (1 + \tfrac12\sum_k (a_k^2 + b_k^2))`.

    Checked: ``r0 > 0``; ``a`` and ``b`` of the same length K (K = 0 is a
    circle); :math:`r(\theta_j) > 0` at every sample; ``n_samples >= 3``.
    """

    r0: Any
    a: Any
    b: Any
    n_samples: int = 512

    def __post_init__(self):
        _check_int("n_samples", self.n_samples, 3)
        r0 = _as_array(self.r0, "r0")
        _check_positive("r0", r0)
        a, b = _as_array(self.a, "a"), _as_array(self.b, "b")
        if a.ndim < 1 or b.ndim < 1 or a.shape[-1] != b.shape[-1]:
            raise ValueError(f"a={_fmt(self.a)}, b={_fmt(self.b)}: a and b must be sequences of the same length K "
                             f"(cos and sin coefficients of modes 1..K), got shapes {a.shape} and {b.shape}")
        _check_finite("a", a)
        _check_finite("b", b)
        _set(self, "r0", r0)
        _set(self, "a", a)
        _set(self, "b", b)
        if _concrete(a, b):
            rel = _star_relative_radius(np.asarray(a, dtype=float), np.asarray(b, dtype=float), self.n_samples)
            if np.any(rel <= 0):
                raise ValueError(f"a={_fmt(self.a)}, b={_fmt(self.b)}: r(theta) must be > 0 at every sample; "
                                 f"min of 1 + sum(a_k cos k theta + b_k sin k theta) is {rel.min():.6g}")

    @property
    def ndim(self) -> int:
        return 2

    def boundary_points(self):
        """The polygon vertices (n_samples, 2), counter-clockwise from theta = 0."""
        return _star_boundary(self.r0, self.a, self.b, self.n_samples)

    def __call__(self, x):
        x = _points(x, 2, "FourierStar")
        return _polygon_sdf(x, self.boundary_points())

    def area(self):
        return jnp.pi * self.r0**2 * (1.0 + 0.5 * jnp.sum(self.a**2 + self.b**2, axis=-1))


# ----------------------------------------------------------------------------
# constructive solid geometry
# ----------------------------------------------------------------------------


def _check_operands(name, a, b):
    for arg, s in (("a", a), ("b", b)):
        if not isinstance(s, Shape):
            raise ValueError(f"{arg}={s!r}: the operands of {name} must be jvortex.bodies.shapes shapes")
    if a.ndim != b.ndim:
        raise ValueError(f"b: a {b.ndim}-D {type(b).__name__} cannot be combined with the {a.ndim}-D "
                         f"{type(a).__name__} a in {name}; allowed: operands of the same dimension")


class _CSG(Shape):
    def __post_init__(self):
        _check_operands(type(self).__name__, self.a, self.b)

    @property
    def ndim(self) -> int:
        return self.a.ndim

    def area(self):
        raise NotImplementedError(f"{type(self).__name__}.area(): the area of a CSG combination has no closed "
                                  "form here; estimate it from the SDF on a grid (fraction of nodes with phi > 0)")


@_pytree()
@dataclasses.dataclass(frozen=True, eq=False)
class Union(_CSG):
    r"""Union of two shapes: :math:`\phi = \max(\phi_a, \phi_b)`.

    The sign is exact everywhere. The magnitude is the exact distance outside
    both solids; inside, it is exact where one operand dominates (the nearest
    boundary point of the union lies on the boundary of the operand that
    gives the max) and otherwise a lower bound of the true distance (e.g.
    inside the overlap of the two).
    """

    a: Any
    b: Any

    def __call__(self, x):
        return jnp.maximum(self.a(x), self.b(x))


@_pytree()
@dataclasses.dataclass(frozen=True, eq=False)
class Intersection(_CSG):
    r"""Intersection of two shapes: :math:`\phi = \min(\phi_a, \phi_b)`.

    The sign is exact everywhere. The magnitude is the exact distance inside
    the intersection; outside, it is exact where one operand dominates and
    otherwise a lower bound of the true distance (e.g. near a corner formed
    by the two boundaries).
    """

    a: Any
    b: Any

    def __call__(self, x):
        return jnp.minimum(self.a(x), self.b(x))


@_pytree()
@dataclasses.dataclass(frozen=True, eq=False)
class Difference(_CSG):
    r"""``a`` minus ``b``: :math:`\phi = \min(\phi_a, -\phi_b)` (the intersection of a with b's complement).

    The sign is exact everywhere; the magnitude is exact inside the result
    and, outside, where one operand dominates (otherwise a lower bound).
    """

    a: Any
    b: Any

    def __call__(self, x):
        return jnp.minimum(self.a(x), -self.b(x))
