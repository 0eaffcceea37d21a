"""Signed distance functions (jvortex.bodies.shapes): sign, distance, gradients, transforms, checks.

Values run in float32 (tolerance ``atol32``); derivatives against central differences (steps of 1e-6) run in
float64 inside the helpers (``with x64(True)``), and so does the ellipse's distance to 1e-12.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import EPS32
from matplotlib.path import Path
from scipy.optimize import brentq

from jvortex.app.cases.base import x64
from jvortex.bodies.shapes import (
    NACA,
    Ball,
    Box,
    Circle,
    Difference,
    Ellipse,
    FourierStar,
    Intersection,
    Polygon,
    RoundedRectangle,
    Transformed,
    Union,
    rotation,
)

N_BOUNDARY = 20000

# jitted once here (compiled per shape type and argument shapes) to keep the file fast
call = jax.jit(lambda s, x: s(x))
value_and_grad_x = jax.jit(jax.vmap(jax.value_and_grad(lambda s, p: s(p), argnums=1), in_axes=(None, 0)))
batch_call = jax.jit(jax.vmap(lambda s, x: s(x), in_axes=(0, None)))


def atol32(*arrays):
    """float32 tolerance of a distance, coordinate or area of size up to ``max(1, |arrays|)``: 8 ulp of it (a few
    roundings per value; measured: the ellipse's distance within ~1.3 ulp of max(1, |x|), test below)."""
    return 8 * EPS32 * max([1.0] + [float(np.max(np.abs(np.asarray(a, float)))) for a in arrays])


#: float32 relative tolerance of a closed-form area (a few products and sums): 8 ulp
AREA32 = 8 * EPS32


# ----------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------


def brute_distance(x, boundary):
    """min_j |x_i - b_j| over a dense boundary sampling (numpy, chunked)."""
    x, boundary = np.asarray(x), np.asarray(boundary)
    out = np.empty(len(x))
    for s in range(0, len(x), 256):
        d2 = np.sum((x[s:s + 256, None, :] - boundary[None]) ** 2, -1)
        out[s:s + 256] = np.sqrt(d2.min(1))
    return out


def spacing(boundary):
    b = np.asarray(boundary)
    return np.max(np.linalg.norm(np.roll(b, -1, 0) - b, axis=-1))


def check_against_brute(shape, x, boundary, inside, tol_extra=0.0, margin=0.02):
    """sign(phi) == inside, |phi| == brute-force distance (the point sampling overestimates it
    by at most ~h^2 / (8 d) at distance d from the boundary, h the sample spacing)."""
    phi = np.asarray(value_and_grad_x(shape, jnp.asarray(x))[0])
    ref = brute_distance(x, boundary)
    keep = ref > margin
    assert keep.sum() > 0.5 * len(x)
    phi, ref, inside = phi[keep], ref[keep], np.asarray(inside)[keep]
    np.testing.assert_array_equal(phi > 0, inside)
    h = spacing(boundary)
    slack = h * h / (2 * ref) + tol_extra
    # round-off of phi in its precision (float32 by default): a few ulp of max(1, |x|)
    r = 8 * np.finfo(phi.dtype).eps * max(1.0, float(np.max(np.abs(x))))
    assert np.all(np.abs(phi) <= ref + r + tol_extra), np.max(np.abs(phi) - ref)
    slack = slack + r
    assert np.all(ref - np.abs(phi) <= slack), np.max(ref - np.abs(phi) - slack)
    return phi


def check_x_gradients(shape, x, eikonal=True, fd=True, h=1e-6):
    """|grad phi| = 1 (eikonal) in the current precision and in float64, and grad phi vs central differences
    (in float64: steps of 1e-6), at points x off the medial axis."""
    x = np.asarray(x, dtype=float)
    if eikonal:  # float32 by default: the gradient of a float32 distance, normalised to ~64 ulp
        g = np.asarray(value_and_grad_x(shape, jnp.asarray(x))[1])
        np.testing.assert_allclose(np.linalg.norm(g, axis=-1), 1.0, atol=max(1e-9, 64 * np.finfo(g.dtype).eps))
    with x64(True):
        x64_ = jnp.asarray(x, jnp.float64)
        _, g = value_and_grad_x(shape, x64_)
        g = np.asarray(g)
        assert g.dtype == np.float64
        if eikonal:
            np.testing.assert_allclose(np.linalg.norm(g, axis=-1), 1.0, atol=1e-9)
        if fd:
            for i in range(x.shape[-1]):
                e = np.zeros(x.shape[-1])
                e[i] = h
                hi = np.asarray(value_and_grad_x(shape, jnp.asarray(x + e, jnp.float64))[0])
                lo = np.asarray(value_and_grad_x(shape, jnp.asarray(x - e, jnp.float64))[0])
                np.testing.assert_allclose(g[:, i], (hi - lo) / (2 * h), rtol=1e-6, atol=1e-7)


def fd_param_grads(make, params, x, h=1e-6):
    """d/dparams sum(make(**params)(x)) by jax.grad and by central differences, per element (in float64)."""
    with x64(True):
        _fd_param_grads(make, params, x, h)


def _fd_param_grads(make, params, x, h):
    x = jnp.asarray(x, jnp.float64)
    params = {k: np.asarray(v, dtype=float) for k, v in params.items()}

    @jax.jit
    @jax.value_and_grad
    def f(p):  # traced parameters: the construction checks are skipped
        return jnp.sum(make(**p)(x))

    _, g = f({k: jnp.asarray(v) for k, v in params.items()})
    for k, v in params.items():
        fd = np.zeros(v.shape)
        for idx in np.ndindex(v.shape):
            hi, lo = dict(params), dict(params)
            hi[k] = v.copy()
            lo[k] = v.copy()
            hi[k][idx] += h
            lo[k][idx] -= h
            fd[idx] = (float(f(hi)[0]) - float(f(lo)[0])) / (2 * h)
        np.testing.assert_allclose(np.asarray(g[k]), fd, rtol=1e-6, atol=1e-7, err_msg=k)


def grid_area(shape, lower, upper, n):
    """Fraction of cell centres with phi > 0, times the box area."""
    xs = [np.linspace(lo, hi, n, endpoint=False) + (hi - lo) / (2 * n) for lo, hi in zip(lower, upper)]
    mesh = np.stack(np.meshgrid(*xs, indexing="ij"), -1)
    phi = np.asarray(shape(jnp.asarray(mesh)))
    return np.mean(phi > 0) * np.prod(np.subtract(upper, lower))


def ellipse_boundary(a, b, n=N_BOUNDARY):
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([a * np.cos(th), b * np.sin(th)], -1)


def polyline(vertices, n=N_BOUNDARY):
    """~n points evenly along the closed polygon through vertices."""
    v = np.asarray(vertices, dtype=float)
    w = np.roll(v, -1, 0)
    lengths = np.linalg.norm(w - v, axis=-1)
    counts = np.maximum(2, np.round(n * lengths / lengths.sum()).astype(int))
    return np.concatenate([v[i] + np.linspace(0, 1, c, endpoint=False)[:, None] * (w[i] - v[i])
                           for i, c in enumerate(counts)])


def rounded_rect_boundary(hx, hy, r, n=N_BOUNDARY):
    """Dense points on the boundary of the rounded rectangle (straight parts and quarter arcs)."""
    ix, iy = hx - r, hy - r
    per = 4 * ix + 4 * iy + 2 * np.pi * r
    pts = []
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        th = np.linspace(0, np.pi / 2, max(2, int(n * (np.pi * r / 2) / per)))
        pts.append(np.stack([sx * (ix + r * np.cos(th)), sy * (iy + r * np.sin(th))], -1))
    for y in (-hy, hy):
        t = np.linspace(-ix, ix, max(2, int(n * 2 * ix / per)))
        pts.append(np.stack([t, np.full_like(t, y)], -1))
    for x in (-hx, hx):
        t = np.linspace(-iy, iy, max(2, int(n * 2 * iy / per)))
        pts.append(np.stack([np.full_like(t, x), t], -1))
    return np.concatenate(pts)


@pytest.fixture
def pts(rng):
    return rng.uniform(-3, 3, (400, 2))


# ----------------------------------------------------------------------------
# circle and ball
# ----------------------------------------------------------------------------


def test_circle_values_sign_and_brute_force(pts):
    c = Circle(1.3)
    np.testing.assert_allclose(np.asarray(c(pts)), 1.3 - np.linalg.norm(pts, axis=-1), atol=atol32(pts))
    th = np.linspace(0, 2 * np.pi, N_BOUNDARY, endpoint=False)
    boundary = 1.3 * np.stack([np.cos(th), np.sin(th)], -1)
    check_against_brute(c, pts, boundary, np.linalg.norm(pts, axis=-1) < 1.3)
    assert c.ndim == 2 and float(c(jnp.zeros(2))) == float(jnp.asarray(1.3))  # the radius, in its precision


def test_circle_gradients_finite_at_centre_and_exact(pts):
    c = Circle(0.7)
    gx = jax.grad(c)(jnp.zeros(2))
    gr = jax.grad(lambda s: s(jnp.zeros(2)))(c)
    assert np.all(np.isfinite(np.asarray(gx))) and float(gr.radius) == 1.0
    assert isinstance(gr, Circle)
    away = np.where(np.linalg.norm(pts, axis=-1, keepdims=True) > 0.1, pts, pts + 0.5)
    check_x_gradients(c, away)
    fd_param_grads(lambda radius: Circle(radius), {"radius": 0.7}, away[:20])


def test_ball_nd_and_volume():
    rng = np.random.default_rng(0)
    x = rng.uniform(-2, 2, (200, 3))
    b = Ball(1.5)
    assert b.ndim == 3
    np.testing.assert_allclose(np.asarray(b(x)), 1.5 - np.linalg.norm(x, axis=-1), atol=atol32(x))
    assert np.all(np.isfinite(np.asarray(jax.grad(b)(jnp.zeros(3)))))
    assert float(jax.grad(lambda s: s(jnp.zeros(3)))(b).radius) == 1.0
    np.testing.assert_allclose(float(b.area()), 4 / 3 * np.pi * 1.5**3, rtol=AREA32)
    np.testing.assert_allclose(float(Ball(2.0, ndim=4).area()), np.pi**2 / 2 * 16, rtol=AREA32)
    np.testing.assert_allclose(float(Ball(2.0, ndim=1).area()), 4.0, rtol=AREA32)
    np.testing.assert_allclose(grid_area(b, [-1.5] * 3, [1.5] * 3, 40), float(b.area()), rtol=0.02)
    check_x_gradients(b, np.where(np.linalg.norm(x, axis=-1, keepdims=True) > 0.1, x, x + 0.5), fd=False)


def test_circle_vmap_jit_and_area():
    radii = jnp.array([0.5, 1.0, 2.0])
    x = jnp.array([[0.3, 0.4], [3.0, 0.0]])
    batched = batch_call(Circle(radii), x)
    np.testing.assert_allclose(np.asarray(batched), [[0.0, -2.5], [0.5, -2.0], [1.5, -1.0]], atol=atol32(x))
    np.testing.assert_allclose(np.asarray(jax.vmap(lambda r: Circle(r)(x))(radii)), np.asarray(batched))
    np.testing.assert_allclose(np.asarray(call(Circle(1.0), x)), [0.5, -2.0])
    np.testing.assert_allclose(np.asarray(Circle(radii).area()), np.pi * np.asarray(radii) ** 2)
    np.testing.assert_allclose(grid_area(Circle(1.0), [-1, -1], [1, 1], 400), np.pi, rtol=2e-3)


# ----------------------------------------------------------------------------
# ellipse
# ----------------------------------------------------------------------------


def ellipse_reference(q, a, b):
    """Signed distance by dense sampling of the angle, then Brent's root of the stationarity
    condition dD/dt = 0 bracketing the best sample (scipy), distance taken as |q - p(t)|."""
    th = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    dt = 2 * np.pi / 4000
    out = []
    for qx, qy in q:
        d2 = (a * np.cos(th) - qx) ** 2 + (b * np.sin(th) - qy) ** 2
        t0 = th[np.argmin(d2)]

        def h(t, qx=qx, qy=qy):  # (p(t) - q) . p'(t)
            return -(a * np.cos(t) - qx) * a * np.sin(t) + (b * np.sin(t) - qy) * b * np.cos(t)

        lo, hi = t0 - 2 * dt, t0 + 2 * dt
        t = brentq(h, lo, hi, xtol=1e-16, rtol=1e-15) if h(lo) < 0 < h(hi) else t0
        d = min(math.hypot(a * np.cos(t) - qx, b * np.sin(t) - qy), math.sqrt(d2.min()))
        out.append(d if (qx / a) ** 2 + (qy / b) ** 2 < 1 else -d)
    return np.array(out)


SPECIAL = np.array([
    [0.0, 0.0], [0.5, 0.0], [-0.5, 0.0], [1.49, 0.0], [1.51, 0.0], [1.9, 0.0], [2.0, 0.0], [2.5, 0.0],
    [-7.0, 0.0], [0.0, 0.3], [0.0, -0.99], [0.0, 1.0], [0.0, 4.0], [1e-9, 1e-9], [0.7, 1e-12],
    [2 * np.cos(0.3), np.sin(0.3)], [1.4, 0.05], [-1.2, -0.1], [30.0, -40.0], [1e-3, -1e3],
])


ELLIPSES = [(2.0, 1.0), (1.0, 2.0), (1.0, 1.0), (1.0, 0.05), (1.0, 1e-3), (3.0, 2.9)]


def _ellipse_points(a, b, rng):
    return np.concatenate([SPECIAL * [a / 2, b], SPECIAL[:, ::-1] * [a, b / 2], rng.normal(0, 1.5, (60, 2)) * [a, b]])


@pytest.mark.x64
@pytest.mark.parametrize("a,b", ELLIPSES)
def test_ellipse_true_distance_1e12(a, b, rng):
    e = Ellipse(a, b)
    q = _ellipse_points(a, b, rng)
    phi = np.asarray(e(jnp.asarray(q)))
    ref = ellipse_reference(q, a, b)
    np.testing.assert_allclose(phi, ref, rtol=0, atol=1e-12 * max(a, b, 1.0))
    assert np.all(np.isfinite(np.asarray(value_and_grad_x(e, jnp.asarray(q))[1])))


@pytest.mark.parametrize("a,b", ELLIPSES)
def test_ellipse_true_distance_float32(a, b, rng):
    """The same points in float32 (as the solver evaluates it): the exact distance of the float32 point to the
    float32 ellipse within 4 ulp of max(1, |q|) (measured: 1.3 ulp), also at b = 1e-3 and near the medial axis."""
    e = Ellipse(a, b)
    q = _ellipse_points(a, b, rng).astype(np.float32)
    phi = np.asarray(e(jnp.asarray(q)))
    assert phi.dtype == np.float32
    ref = ellipse_reference(q.astype(float), float(np.float32(a)), float(np.float32(b)))
    scale = np.maximum(1.0, np.linalg.norm(q.astype(float), axis=-1))
    assert np.max(np.abs(phi - ref) / scale) <= 4 * EPS32
    assert np.all(np.isfinite(np.asarray(value_and_grad_x(e, jnp.asarray(q))[1])))


def test_ellipse_brute_force_and_eikonal(pts):
    e = Ellipse(2.0, 1.0)
    inside = (pts[:, 0] / 2) ** 2 + pts[:, 1] ** 2 < 1
    check_against_brute(e, pts, ellipse_boundary(2.0, 1.0), inside)
    # on the medial axis (the major-axis segment |x| < (a^2 - b^2)/a) the gradient is one of the two branches
    on_axis = np.array([[0.3, 0.0], [-1.0, 0.0], [0.0, 0.0]])
    check_x_gradients(e, np.concatenate([on_axis, pts[3:]]), fd=False)
    check_x_gradients(e, pts, eikonal=False)


def test_ellipse_gradients_vs_finite_differences(rng):
    # (not on the medial axis |x| < 1.5, y = 0, where phi has a kink in y)
    x = np.concatenate([rng.normal(0, 1.2, (12, 2)) * [2, 1],
                        [[0.5, 1e-3], [2.5, 0.0], [0.0, 0.4], [0.0, -2.0], [1.0, -1e-3], [1e-9, 0.5]]])
    check_x_gradients(Ellipse(2.0, 1.0), x, eikonal=False)
    fd_param_grads(lambda a, b: Ellipse(a, b), {"a": 2.0, "b": 1.0}, x)
    fd_param_grads(lambda a, b: Ellipse(a, b), {"a": 0.8, "b": 1.7}, x)


@pytest.mark.x64
def test_ellipse_second_derivatives_vs_finite_differences(rng):
    """d(grad_x phi)/da and the Hessian in x (the implicit Newton term)."""
    x = jnp.asarray(rng.normal(0, 1.2, (8, 2)) * [2, 1])
    grad_x = jax.jit(jax.vmap(jax.grad(lambda p, a, b: Ellipse(a, b)(p)), in_axes=(0, None, None)))
    h = 1e-5
    dga = jax.jit(jax.jacfwd(grad_x, argnums=1))(x, 2.0, 1.0)
    fd = (grad_x(x, 2.0 + h, 1.0) - grad_x(x, 2.0 - h, 1.0)) / (2 * h)
    np.testing.assert_allclose(np.asarray(dga), np.asarray(fd), rtol=1e-5, atol=1e-6)
    hess = jax.jit(jax.vmap(jax.hessian(Ellipse(2.0, 1.0))))(x)
    fdh = np.stack([(grad_x(x + h * e, 2.0, 1.0) - grad_x(x - h * e, 2.0, 1.0)) / (2 * h) for e in jnp.eye(2)], -1)
    np.testing.assert_allclose(np.asarray(hess), fdh, rtol=1e-5, atol=1e-6)


def test_ellipse_vmap_jit_area():
    a, b = jnp.array([1.0, 2.0, 3.0]), jnp.array([0.5, 1.0, 0.1])
    x = jnp.array([[0.2, 0.1], [4.0, -1.0]])
    batched = batch_call(Ellipse(a, b), x)
    loop = np.stack([np.asarray(Ellipse(float(ai), float(bi))(x)) for ai, bi in zip(a, b)])
    np.testing.assert_allclose(np.asarray(batched), loop, atol=atol32(x))
    np.testing.assert_allclose(np.asarray(call(Ellipse(2.0, 1.0), x)),
                               np.asarray(Ellipse(2.0, 1.0)(x)), atol=atol32(x))
    e = Ellipse(2.0, 0.7)
    np.testing.assert_allclose(float(e.area()), np.pi * 1.4, rtol=AREA32)
    np.testing.assert_allclose(grid_area(e, [-2, -0.7], [2, 0.7], 400), np.pi * 1.4, rtol=3e-3)


# ----------------------------------------------------------------------------
# box / rounded rectangle
# ----------------------------------------------------------------------------


def box_reference(x, h, r):
    """Signed distance of the rounded box from the clip projection onto the inner box."""
    inner = np.asarray(h) - r
    proj = np.clip(x, -inner, inner)
    out = np.linalg.norm(x - proj, axis=-1)
    depth = np.min(inner - np.abs(x), axis=-1)  # > 0 inside the inner box
    return np.where(out > 0, r - out, r + depth)


@pytest.mark.parametrize("r", [0.0, 0.3, 0.5])
def test_box_2d_brute_force_and_reference(r, pts):
    b = RoundedRectangle([1.5, 0.5], r) if r > 0 else Box([1.5, 0.5])
    boundary = rounded_rect_boundary(1.5, 0.5, r)
    inside = box_reference(pts, [1.5, 0.5], r) > 0
    check_against_brute(b, pts, boundary, inside)
    np.testing.assert_allclose(np.asarray(b(pts)), box_reference(pts, [1.5, 0.5], r), atol=atol32(pts))
    check_x_gradients(b, pts)


def test_box_3d_values_gradients_volume(rng):
    h, r = np.array([1.0, 0.6, 0.8]), 0.25
    b = Box(h, r)
    assert b.ndim == 3
    x = rng.uniform(-1.5, 1.5, (300, 3))
    np.testing.assert_allclose(np.asarray(b(x)), box_reference(x, h, r), atol=atol32(x))
    check_x_gradients(b, x, fd=False)
    fd_param_grads(lambda half_widths, radius: Box(half_widths, radius),
                   {"half_widths": h, "radius": r}, x[:30])
    L = 2 * (h - r)
    steiner = (np.prod(L) + r * 2 * (L[0] * L[1] + L[1] * L[2] + L[0] * L[2])
               + np.pi * r**2 * L.sum() + 4 / 3 * np.pi * r**3)
    np.testing.assert_allclose(float(b.area()), steiner, rtol=AREA32)
    np.testing.assert_allclose(float(Box(h).area()), 8 * np.prod(h), rtol=AREA32)
    np.testing.assert_allclose(float(Box([1.0] * 3, 1.0).area()), 4 / 3 * np.pi, rtol=AREA32)
    np.testing.assert_allclose(grid_area(b, -h, h, 48), steiner, rtol=0.02)


def test_box_2d_area_gradients_vmap():
    b = RoundedRectangle([1.0, 0.5], 0.2)
    L = np.array([1.6, 0.6])
    np.testing.assert_allclose(float(b.area()), L.prod() + 0.4 * L.sum() + np.pi * 0.04, rtol=AREA32)
    np.testing.assert_allclose(grid_area(b, [-1, -0.5], [1, 0.5], 400), float(b.area()), rtol=3e-3)
    np.testing.assert_allclose(float(Box([1.0, 0.5], 0.5).area()), 1.0 + np.pi * 0.25, rtol=AREA32)  # stadium
    x = np.array([[0.1, 0.2], [0.95, 0.45], [1.3, 0.9], [-0.2, -0.7], [0.0, 0.05]])
    fd_param_grads(lambda half_widths, radius: RoundedRectangle(half_widths, radius),
                   {"half_widths": [1.0, 0.5], "radius": 0.2}, x)
    hw, rad = jnp.array([[1.0, 0.5], [2.0, 1.0]]), jnp.array([0.1, 0.5])
    batched = batch_call(Box(hw, rad), jnp.asarray(x))
    for k in range(2):
        np.testing.assert_allclose(np.asarray(batched[k]), box_reference(x, np.asarray(hw[k]), float(rad[k])),
                                   atol=atol32(x))
    np.testing.assert_allclose(np.asarray(Box(hw, rad).area()),
                               [float(Box(np.asarray(hw[k]), float(rad[k])).area()) for k in range(2)])
    assert isinstance(b, Box) and b.ndim == 2


# ----------------------------------------------------------------------------
# polygon
# ----------------------------------------------------------------------------

L_SHAPE = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float) - 0.8


@pytest.mark.parametrize("orientation", [1, -1])
def test_polygon_nonconvex_brute_force(orientation, rng):
    v = L_SHAPE[::orientation]
    p = Polygon(v)
    x = rng.uniform(-2, 2, (400, 2))
    inside = Path(v).contains_points(x)
    check_against_brute(p, x, polyline(v), inside)
    check_x_gradients(p, x, fd=orientation == 1)
    np.testing.assert_allclose(float(p.area()), 3.0, rtol=AREA32)
    np.testing.assert_allclose(grid_area(p, [-0.8, -0.8], [1.2, 1.2], 200), 3.0, rtol=1e-12)


def test_polygon_random_star_and_gradients(rng):
    th = np.sort(rng.uniform(0, 2 * np.pi, 9))
    v = (1 + 0.5 * rng.uniform(size=9))[:, None] * np.stack([np.cos(th), np.sin(th)], -1)
    p = Polygon(v)
    x = rng.uniform(-2, 2, (300, 2))
    check_against_brute(p, x, polyline(v), Path(v).contains_points(x))
    check_x_gradients(p, x)
    fd_param_grads(lambda vertices: Polygon(vertices), {"vertices": v}, x[:15])
    area = 0.5 * abs(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))
    np.testing.assert_allclose(float(p.area()), area, rtol=AREA32)
    g = jax.jit(jax.grad(lambda q: q.area()))(p)  # d(area)/d(vertices) by the shoelace formula
    assert g.vertices.shape == v.shape


def test_polygon_vmap_jit_chunking_and_boundary(monkeypatch):
    import jvortex.bodies.shapes as shapes

    sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
    batch = Polygon(np.stack([sq, 2 * sq]))
    x = jnp.array([[0.0, 0.5], [1.5, 0.0], [3.0, 3.0]])
    out = batch_call(batch, x)
    np.testing.assert_allclose(np.asarray(out), [[0.5, -0.5, -2 * np.sqrt(2)], [1.5, 0.5, -np.sqrt(2)]])
    np.testing.assert_allclose(np.asarray(call(Polygon(sq), x)), out[0])
    # the chunked (lax.map) path gives the same values
    grid = jnp.asarray(np.random.default_rng(3).uniform(-2, 2, (37, 5, 2)))
    def loss():  # a new jit each time: the chunk size is read when tracing
        return jax.jit(jax.value_and_grad(lambda v, x: jnp.sum(Polygon(v)(x) ** 2), argnums=(0, 1)))

    full, full_grads = Polygon(sq)(grid), loss()(sq, grid)
    assert "scan" not in str(jax.make_jaxpr(lambda x: Polygon(sq)(x))(grid))  # one vectorised pass
    monkeypatch.setattr(shapes, "_POLYGON_CHUNK", 12)
    np.testing.assert_array_equal(np.asarray(Polygon(sq)(grid)), np.asarray(full))
    chunked = loss()(sq, grid)
    assert "scan" in str(jax.make_jaxpr(lambda x: Polygon(sq)(x))(grid))  # the lax.map path
    for g_chunked, g_full in zip(jax.tree_util.tree_leaves(chunked), jax.tree_util.tree_leaves(full_grads)):
        np.testing.assert_allclose(np.asarray(g_chunked), np.asarray(g_full), atol=atol32(g_full))
    assert full.shape == (37, 5)
    # points on the boundary and at vertices: zero, with finite gradients
    on = jnp.array([[1.0, 0.0], [1.0, 1.0], [0.0, -1.0]])
    np.testing.assert_allclose(np.asarray(Polygon(sq)(on)), 0.0, atol=1e-15)
    assert np.all(np.isfinite(np.asarray(value_and_grad_x(Polygon(sq), on)[1])))


# ----------------------------------------------------------------------------
# NACA airfoil
# ----------------------------------------------------------------------------


def naca_dense(t, m, p, c=1.0, n=N_BOUNDARY // 2):
    """Dense points of the smooth airfoil, written independently of the module (numpy)."""
    beta = np.linspace(0, np.pi, n)
    u = 0.5 * (1 - np.cos(beta))
    yt = 5 * t * (0.2969 * np.sqrt(u) - 0.1260 * u - 0.3516 * u**2 + 0.2843 * u**3 - 0.1036 * u**4)
    if m > 0:
        yc = np.where(u < p, m / p**2 * (2 * p * u - u**2), m / (1 - p) ** 2 * ((1 - 2 * p) + 2 * p * u - u**2))
        dy = np.where(u < p, 2 * m / p**2 * (p - u), 2 * m / (1 - p) ** 2 * (p - u))
    else:
        yc = dy = np.zeros_like(u)
    th = np.arctan(dy)
    upper = np.stack([u - yt * np.sin(th), yc + yt * np.cos(th)], -1) * c
    lower = np.stack([u + yt * np.sin(th), yc - yt * np.cos(th)], -1) * c
    return np.concatenate([upper[::-1], lower[1:-1]])


@pytest.mark.parametrize("digits", ["0012", "2412"])
def test_naca_brute_force(digits, rng):
    s = NACA.from_digits(digits)
    t = int(digits[2:]) / 100
    m, p = int(digits[0]) / 100, int(digits[1]) / 10
    dense = naca_dense(t, m, p)
    x = np.concatenate([rng.uniform([-0.2, -0.3], [1.2, 0.3], (300, 2)),
                        rng.uniform([0.02, -0.03], [0.9, 0.07], (100, 2))])
    inside = Path(dense).contains_points(x)
    # documented polygon error ~ (pi / (n - 1))^2 c / 16 = 3.9e-6 c at n = 400
    check_against_brute(s, x, dense, inside, tol_extra=5e-6, margin=0.003)
    assert int(inside.sum()) > 40
    check_x_gradients(s, x, fd=False)
    if m == 0:  # symmetric
        xm = x * [1, -1]
        np.testing.assert_allclose(np.asarray(s(x)), np.asarray(s(xm)), atol=atol32(x))
    # the leading edge is at the origin, the trailing edge at (c, 0), max thickness t at ~30% chord
    np.testing.assert_allclose(np.asarray(s(jnp.array([[0.0, 0.0], [1.0, 0.0]]))), 0.0, atol=atol32())
    up, lo = s.surfaces()
    assert abs(float(jnp.max(up[:, 1] - lo[:, 1])) - t) < 2e-3


def test_naca_digits_chord_and_area():
    s = NACA.from_digits("2412", chord=2.0)
    np.testing.assert_allclose([float(s.thickness), float(s.camber), float(s.camber_position), float(s.chord)],
                               [0.12, 0.02, 0.4, 2.0])
    assert NACA.from_digits("0012").n_samples == 400
    # symmetric: A = 2 * 5 t c^2 (0.2969 * 2/3 - 0.1260/2 - 0.3516/3 + 0.2843/4 - 0.1036/5)
    exact = 10 * 0.12 * (0.2969 * 2 / 3 - 0.1260 / 2 - 0.3516 / 3 + 0.2843 / 4 - 0.1036 / 5)
    np.testing.assert_allclose(float(NACA(0.12).area()), exact, rtol=AREA32)
    for t, m, p in [(0.12, 0.02, 0.4), (0.3, 0.09, 0.9), (0.05, 0.06, 0.15)]:
        fine = naca_dense(t, m, p, n=100000)
        shoelace = 0.5 * abs(np.sum(fine[:, 0] * np.roll(fine[:, 1], -1) - np.roll(fine[:, 0], -1) * fine[:, 1]))
        # float32: the closed form, a sum of a dozen products (the polyline's own error is ~1e-9)
        np.testing.assert_allclose(float(NACA(t, m, p).area()), shoelace, rtol=4 * AREA32)
    np.testing.assert_allclose(float(s.area()), 4 * float(NACA(0.12, 0.02, 0.4).area()), rtol=AREA32)
    np.testing.assert_allclose(grid_area(NACA(0.12, 0.02, 0.4, n_samples=100), [0, -0.1], [1, 0.15], 150),
                               float(NACA(0.12, 0.02, 0.4).area()), rtol=0.02)


def test_naca_gradients_vmap_jit(rng):
    x = np.concatenate([rng.uniform([-0.1, -0.15], [1.1, 0.15], (10, 2)), [[0.3, 0.01], [0.5, -0.02]]])
    def make(thickness, camber, camber_position, chord):
        return NACA(thickness, camber, camber_position, chord, n_samples=60)

    fd_param_grads(make, {"thickness": 0.12, "camber": 0.03, "camber_position": 0.45, "chord": 1.2}, x)
    with x64(True):  # a central difference with a step of 1e-6
        as64 = lambda v: jnp.asarray(v, jnp.float64)  # noqa: E731
        g = jax.jit(jax.grad(lambda s: s.area()))(NACA(as64(0.12), as64(0.03), as64(0.45)))
        h = 1e-6
        fd = (float(NACA(as64(0.12), as64(0.03), as64(0.45 + h)).area())
              - float(NACA(as64(0.12), as64(0.03), as64(0.45 - h)).area())) / (2 * h)
        np.testing.assert_allclose(float(g.camber_position), fd, rtol=1e-6)
    ts = jnp.array([0.08, 0.12, 0.2])
    xj = jnp.asarray(x)
    # vmap maps every leaf: batch all of them (or vmap the constructor)
    batched = batch_call(NACA(ts, jnp.full(3, 0.02), jnp.full(3, 0.4), jnp.ones(3)), xj)
    for k, t in enumerate(ts):  # jitted one at a time
        np.testing.assert_allclose(np.asarray(batched[k]), np.asarray(call(NACA(float(t), 0.02, 0.4), xj)),
                                   atol=atol32(x))
    np.testing.assert_allclose(np.asarray(NACA(0.2, 0.02, 0.4)(xj)), np.asarray(batched[2]), atol=atol32(x))  # eager
    leaves, treedef = jax.tree_util.tree_flatten(NACA(0.12, n_samples=50))
    assert len(leaves) == 4 and jax.tree_util.tree_unflatten(treedef, leaves).n_samples == 50


# ----------------------------------------------------------------------------
# Fourier star
# ----------------------------------------------------------------------------

STAR = dict(r0=1.0, a=[0.1, 0.0, 0.15], b=[0.05, -0.1, 0.0])


def star_dense(r0, a, b, n=N_BOUNDARY):
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    k = np.arange(1, len(a) + 1)
    r = r0 * (1 + np.cos(np.outer(th, k)) @ a + np.sin(np.outer(th, k)) @ b)
    return r[:, None] * np.stack([np.cos(th), np.sin(th)], -1)


def test_fourier_star_brute_force_and_error_bound(rng):
    s = FourierStar(**STAR)
    dense = star_dense(**STAR)
    x = rng.uniform(-1.6, 1.6, (400, 2))
    bound = (2 * np.pi / 512) ** 2 / 8 * (1 + sum((1 + k) ** 2 * (abs(a) + abs(b))
                                                  for k, (a, b) in enumerate(zip(STAR["a"], STAR["b"]), 1)))
    check_against_brute(s, x, dense, Path(dense).contains_points(x), tol_extra=bound)
    check_x_gradients(s, x)
    # the documented O((2 pi / n)^2 r0) error, close to the boundary too
    near = star_dense(**STAR, n=400) * (1 + rng.uniform(-0.01, 0.01, (400, 1)))
    ref = brute_distance(near, dense)
    err = np.abs(np.abs(np.asarray(s(jnp.asarray(near)))) - ref)
    assert err.max() < bound + spacing(dense) ** 2 / (2 * ref.min() + 1e-300) + 1e-6
    coarse = FourierStar(**STAR, n_samples=64)
    assert np.max(np.abs(np.asarray(coarse(jnp.asarray(near))) - np.asarray(s(jnp.asarray(near))))) > 10 * bound


def test_fourier_star_area_gradients_vmap():
    s = FourierStar(**STAR)
    a, b = np.array(STAR["a"]), np.array(STAR["b"])
    exact = np.pi * (1 + 0.5 * np.sum(a**2 + b**2))
    np.testing.assert_allclose(float(s.area()), exact, rtol=AREA32)
    fine = star_dense(**STAR, n=200000)
    shoelace = 0.5 * abs(np.sum(fine[:, 0] * np.roll(fine[:, 1], -1) - np.roll(fine[:, 0], -1) * fine[:, 1]))
    np.testing.assert_allclose(exact, shoelace, rtol=1e-9)
    np.testing.assert_allclose(grid_area(FourierStar(**STAR, n_samples=128), [-1.5, -1.5], [1.5, 1.5], 150),
                               exact, rtol=1e-2)
    x = np.random.default_rng(5).uniform(-1.5, 1.5, (12, 2))
    make = lambda r0, a, b: FourierStar(r0, a, b, n_samples=64)  # noqa: E731
    fd_param_grads(make, {"r0": 1.0, "a": a, "b": b}, x)
    r0s = jnp.array([0.8, 1.0, 1.3])
    xj = jnp.asarray(x)
    batched = batch_call(FourierStar(r0s, np.tile(a, (3, 1)), np.tile(b, (3, 1))), xj)
    for k, r in enumerate(r0s):
        np.testing.assert_allclose(np.asarray(batched[k]), np.asarray(FourierStar(float(r), a, b)(xj)),
                                   atol=atol32(x))
    np.testing.assert_allclose(np.asarray(FourierStar(1.0, [], [])(xj)),
                               1 - np.linalg.norm(x, axis=-1), atol=(2 * np.pi / 512) ** 2 / 8 + atol32(x))


# ----------------------------------------------------------------------------
# transforms and CSG
# ----------------------------------------------------------------------------


def test_rotation_matrix():
    R = np.asarray(rotation(0.3))
    np.testing.assert_allclose(R @ R.T, np.eye(2), atol=atol32())
    np.testing.assert_allclose(np.linalg.det(R), 1.0, rtol=atol32())
    np.testing.assert_allclose(np.asarray(rotation(np.pi / 2)) @ [1.0, 0.0], [0.0, 1.0], atol=atol32())
    assert rotation(jnp.zeros(4)).shape == (4, 2, 2)


def test_transformed_offset_rotation_and_gradients(pts):
    off = np.array([0.4, -0.3])
    t = Transformed(Circle(1.0), off)
    np.testing.assert_allclose(np.asarray(t(pts)), 1.0 - np.linalg.norm(pts - off, axis=-1), atol=atol32(pts))
    # rotating an ellipse by 90 degrees swaps its axes
    np.testing.assert_allclose(np.asarray(Transformed(Ellipse(2.0, 1.0), [0.0, 0.0], np.pi / 2)(pts)),
                               np.asarray(Ellipse(1.0, 2.0)(pts)), atol=atol32(pts))
    # a rotated offset box equals its reference in the body frame
    ang = 0.7
    box = Transformed(Box([1.0, 0.3], 0.1), off, ang)
    R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    body = (pts - off) @ R
    np.testing.assert_allclose(np.asarray(box(pts)), box_reference(body, [1.0, 0.3], 0.1), atol=atol32(pts))
    np.testing.assert_allclose(np.asarray(box.to_body(pts)), body, atol=atol32(pts))
    check_x_gradients(box, pts)
    assert float(box.area()) == float(Box([1.0, 0.3], 0.1).area()) and box.ndim == 2
    make = lambda offset, angle, a, b: Transformed(Ellipse(a, b), offset, angle)  # noqa: E731
    fd_param_grads(make, {"offset": off, "angle": 0.4, "a": 1.5, "b": 0.6}, pts[:15])
    g = jax.jit(jax.grad(lambda s: jnp.sum(s(jnp.asarray(pts[:5])))))(Transformed(Circle(1.0), off, 0.2))
    assert isinstance(g, Transformed) and isinstance(g.shape, Circle)
    # angle=None means no rotation, in 2-D and in 3-D
    np.testing.assert_allclose(np.asarray(Transformed(Circle(1.0), off, None)(pts)), np.asarray(t(pts)))
    b3 = Transformed(Ball(1.0), [1.0, 2.0, 3.0], angle=None)
    assert b3.ndim == 3 and abs(float(b3(jnp.array([1.0, 2.0, 3.5]))) - 0.5) < atol32([3.5])
    assert Transformed(Ball(1.0), [0.0, 0.0, 0.0]).angle is None  # the default 0.0 means no rotation
    np.testing.assert_allclose(np.asarray(call(box, pts)), np.asarray(box(pts)), atol=atol32(pts))  # jit vs eager
    offs = jnp.array([[0.0, 0.0], [1.0, 0.0]])
    batched = jax.vmap(lambda o: Transformed(Circle(1.0), o, 0.0)(jnp.zeros(2)))(offs)
    np.testing.assert_allclose(np.asarray(batched), [1.0, 0.0])


def test_csg_sign_logic_and_values(pts):
    a = Circle(1.0)
    b = Transformed(Box([0.8, 0.5]), [0.9, 0.2], 0.3)
    pa, pb = np.asarray(a(pts)), np.asarray(b(pts))
    u, i, d = Union(a, b), Intersection(a, b), Difference(a, b)
    np.testing.assert_array_equal(np.asarray(u(pts)), np.maximum(pa, pb))
    np.testing.assert_array_equal(np.asarray(i(pts)), np.minimum(pa, pb))
    np.testing.assert_array_equal(np.asarray(d(pts)), np.minimum(pa, -pb))
    np.testing.assert_array_equal(np.asarray(u(pts)) > 0, (pa > 0) | (pb > 0))
    np.testing.assert_array_equal(np.asarray(i(pts)) > 0, (pa > 0) & (pb > 0))
    np.testing.assert_array_equal(np.asarray(d(pts)) > 0, (pa > 0) & ~(pb > 0))
    assert u.ndim == 2
    for s in (u, i, d):
        with pytest.raises(NotImplementedError, match="area"):
            s.area()
    # exact outside a union of disjoint circles; nested CSG, jit and gradients through the tree
    two = Union(Transformed(Circle(0.5), [-1.0, 0.0]), Transformed(Circle(0.5), [1.0, 0.0]))
    th = np.linspace(0, 2 * np.pi, N_BOUNDARY // 2, endpoint=False)
    ring = 0.5 * np.stack([np.cos(th), np.sin(th)], -1)
    boundary = np.concatenate([ring - [1, 0], ring + [1, 0]])
    inside = (np.linalg.norm(pts - [1, 0], axis=-1) < 0.5) | (np.linalg.norm(pts + [1, 0], axis=-1) < 0.5)
    check_against_brute(two, pts, boundary, inside)
    nested = Difference(Union(a, b), Transformed(Ellipse(0.3, 0.2), [0.0, 0.0]))
    np.testing.assert_allclose(np.asarray(call(nested, pts)), np.asarray(nested(pts)), atol=atol32(pts))  # jit, eager
    g = jax.jit(jax.grad(lambda s: jnp.sum(s(jnp.asarray(pts)))))(nested)
    assert isinstance(g, Difference) and np.isfinite(float(g.a.a.radius))


# ----------------------------------------------------------------------------
# pytree behaviour
# ----------------------------------------------------------------------------


def test_pytree_rebuild_skips_checks():
    """Gradients, zeros and tracers are valid leaves: no ValueError when JAX rebuilds a shape."""
    c = Circle(1.0)
    g = jax.grad(lambda s: -s(jnp.zeros(2)))(c)  # d/dr = -1 < 0
    assert float(g.radius) == -1.0
    zeros = jax.tree_util.tree_map(jnp.zeros_like, Polygon([[0, 0], [1, 0], [0, 1]]))
    assert float(jnp.sum(zeros.vertices)) == 0.0
    assert jax.tree_util.tree_structure(NACA(0.12)) == jax.tree_util.tree_structure(NACA(0.2, 0.01, 0.3))
    assert jax.tree_util.tree_structure(NACA(0.12)) != jax.tree_util.tree_structure(NACA(0.12, n_samples=10))
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(Transformed(c, [0.0, 0.0]))[0]]
    assert paths == [".shape.radius", ".offset", ".angle"]
    # a shape built from traced (even invalid) values inside jit is not checked
    f = jax.jit(lambda r: Circle(r)(jnp.zeros(2)))
    assert float(f(-1.0)) == -1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.radius = 2.0


# ----------------------------------------------------------------------------
# bad input
# ----------------------------------------------------------------------------

BOWTIE = [[0, 0], [2, 1], [2, 0], [0, 2]]

BAD = [
    (lambda: Circle(0.0), "radius"),
    (lambda: Circle(-1.0), "radius"),
    (lambda: Circle(float("nan")), "radius"),
    (lambda: Circle("big"), "radius"),
    (lambda: Ball(float("inf")), "radius"),
    (lambda: Ball(1.0, ndim=0), "ndim"),
    (lambda: Ellipse(1.0, 0.0), "b="),
    (lambda: Ellipse(-2.0, 1.0), "a="),
    (lambda: Box([1.0, 0.0]), "half_widths"),
    (lambda: Box([1.0, np.inf]), "half_widths"),
    (lambda: Box(1.0), "half_widths"),
    (lambda: Box([1.0, 0.5], -0.1), "radius"),
    (lambda: Box([1.0, 0.5], 0.6), "radius"),
    (lambda: RoundedRectangle([1.0, 0.5, 0.5], 0.1), "half_widths"),
    (lambda: Polygon([[0, 0], [1, 0]]), "vertices"),
    (lambda: Polygon([[0, 0], [1, 0], [2, 0]]), "vertices.*zero area"),
    (lambda: Polygon(BOWTIE), "vertices.*intersect"),
    (lambda: Polygon([[0, 0], [1, 0], [1, 0], [0, 1]]), "vertices.*coincide"),
    (lambda: Polygon([[0, 0, 0], [1, 0, 0], [0, 1, 0]]), "vertices"),
    (lambda: Polygon([[0, 0], [1, np.nan], [0, 1]]), "vertices"),
    (lambda: Polygon(np.stack([[[0, 0], [1, 0], [1, 1], [0, 1]], BOWTIE])), "vertices.*polygon 1 of the batch"),
    (lambda: NACA(0.0), "thickness"),
    (lambda: NACA(0.5), "thickness"),
    (lambda: NACA(0.12, camber=0.1), "camber="),
    (lambda: NACA(0.12, camber=-0.01), "camber="),
    (lambda: NACA(0.12, 0.02, 0.0), "camber_position"),
    (lambda: NACA(0.12, 0.02, 1.0), "camber_position"),
    (lambda: NACA(0.12, chord=0.0), "chord"),
    (lambda: NACA(0.12, n_samples=2), "n_samples"),
    (lambda: NACA(0.4, 0.0999, 0.01), "thickness.*camber.*not a simple polygon"),
    (lambda: NACA.from_digits("241"), "digits"),
    (lambda: NACA.from_digits("2012"), "digits"),
    (lambda: FourierStar(0.0, [0.1], [0.0]), "r0"),
    (lambda: FourierStar(1.0, [0.1, 0.2], [0.0]), "a=.*b="),
    (lambda: FourierStar(1.0, [1.5], [0.0]), "a=.*b=.*r\\(theta\\)"),
    (lambda: FourierStar(1.0, [0.1], [0.1], n_samples=2), "n_samples"),
    (lambda: Transformed(Circle(1.0), [0.0, 0.0, 0.0]), "offset"),
    (lambda: Transformed(Circle(1.0), [0.0, np.nan]), "offset"),
    (lambda: Transformed(Ball(1.0), [0.0, 0.0, 0.0], 0.5), "angle"),
    (lambda: Transformed(lambda x: x, [0.0, 0.0]), "shape"),
    (lambda: Union(Circle(1.0), Ball(1.0)), "b:"),
    (lambda: Intersection(Circle(1.0), 3.0), "b="),
    (lambda: Circle(1.0)(jnp.zeros((4, 3))), "x:"),
]


@pytest.mark.parametrize("make,match", BAD, ids=[f"bad{i}" for i in range(len(BAD))])
def test_bad_input_raises(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_error_message_names_value_and_allowed():
    with pytest.raises(ValueError, match=r"radius=-1\.0: must be finite and > 0"):
        Circle(-1.0)
    with pytest.raises(ValueError, match=r"thickness=0\.5: must be finite and in \(0, 0\.4\]"):
        NACA(0.5)
    with pytest.raises(ValueError, match=r"radius=0\.6: .*<= the smallest half width \(0\.5\)"):
        Box([1.0, 0.5], 0.6)


def test_polygon_inside_test_is_exact_at_vertices_in_float32():
    """A node level with a vertex is not counted as two crossings (float32 a + (b - a) != b)."""
    star = FourierStar(jnp.float32(0.5), jnp.zeros(1, jnp.float32), jnp.zeros(1, jnp.float32), n_samples=8)
    x = jnp.asarray([[-2.5, 0.0], [2.5, 0.0], [0.0, 0.0]], jnp.float32)
    phi = np.asarray(star(x))
    assert phi[0] < 0 and phi[1] < 0 and phi[2] > 0


def test_naca_closed_thickness_bound_in_float32():
    """float32 rounds 0.4 up (to 0.40000001): the documented bound thickness <= 0.4 is compared in the leaf's own
    precision, so NACA(0.4) is accepted in float32 too (it was refused: the check compared in float64)."""
    assert jnp.asarray(0.4).dtype == jnp.float32 and float(jnp.asarray(0.4)) > 0.4
    assert float(NACA(0.4).thickness) == pytest.approx(0.4)
    with pytest.raises(ValueError, match=r"thickness=0\.4001"):
        NACA(0.4001)


def test_naca_area_in_float32_then_float64():
    """The area's quadrature nodes are Python floats: JAX (0.10) caches the float32 constant it makes of a numpy array
    captured by a traced function and reuses it once jax_enable_x64 is on, which made the float64 area (and its
    gradient) fail with "lax.mul requires arguments to have the same dtypes" after any float32 use."""
    with x64(False):
        s32 = NACA(0.12, 0.03, 0.45)
        a32 = float(s32.area())
        jax.grad(lambda s: s.area())(s32)
    with x64(True):
        s64 = NACA(*(jnp.asarray(v, jnp.float64) for v in (0.12, 0.03, 0.45)))
        a64 = s64.area()
        g = jax.grad(lambda s: s.area())(s64)
        assert a64.dtype == jnp.float64 and g.camber_position.dtype == jnp.float64
    assert float(a64) == pytest.approx(a32, rel=AREA32)
