"""Level-set tools: smoothed Heaviside/delta, surface deltas, perimeters (jvortex.bodies.levelset)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import EPS32

from jvortex.bodies import levelset as ls
from jvortex.core.grid import Grid

grad_jit = jax.jit(ls.gradient, static_argnums=(1, 2))
CENTRE = np.array([0.0123, -0.0311])  # off-node: no |x| = 0 on the grid
CONFIGS = {  # label -> (method, options)
    "smereka": ("smereka", {}),
    "regularized": ("regularized", {}),
    "renormalized": ("renormalized", {}),
    "bspline5": ("renormalized", {"kernel": "bspline5", "order": 4}),
    "bspline5c": ("renormalized", {"kernel": "bspline5c", "order": 4}),
    "cosine": ("renormalized", {"kernel": "cosine"}),
}


def circle_radius(h, half=1.2):
    """|x - CENTRE| on [-half, half)^2 with spacing h."""
    g = Grid((int(round(2 * half / h)),) * 2, -half, half, "unbounded")
    X, Y = g.mesh()
    return jnp.asarray(np.hypot(X - CENTRE[0], Y - CENTRE[1]))


@jax.jit
def _perimeters(phi, h):
    return jnp.stack([ls.perimeter(phi, h, m, **o) for m, o in CONFIGS.values()])


def perim(label, phi, h):
    method, opts = CONFIGS[label]
    return ls.perimeter(phi, h, method, **opts)


def all_perimeters(phi, h):
    """{label: perimeter} of every configuration, in one compiled call."""
    return dict(zip(CONFIGS, np.asarray(_perimeters(phi, h))))


# ------------------------------------------------------------------ 1-D kernels


def test_heaviside_limits_and_smoothness():
    eps = 0.3
    phi = jnp.linspace(-1, 1, 2001)
    H = ls.heaviside(phi, eps)
    assert np.all(np.asarray(H)[np.asarray(phi) < -eps] == 0)
    assert np.all(np.asarray(H)[np.asarray(phi) > eps] == 1)
    assert float(ls.heaviside(0.0, eps)) == pytest.approx(0.5)
    assert np.diff(np.asarray(H)).min() > -1e-15  # monotone (to round-off)
    # C^1: H' = delta everywhere (continuous at +-eps, where both vanish); float32: the derivative of a float32
    # polynomial, a few ulp of 1/eps (measured: 1.8)
    dH = jax.vmap(jax.grad(lambda p: ls.heaviside(p, eps)))(phi)
    np.testing.assert_allclose(dH, ls.delta(phi, eps), atol=16 * EPS32 / eps)
    for edge in (-eps, eps):
        assert float(ls.delta(edge, eps)) == 0.0


@pytest.mark.x64  # probed 1e-9 from the edges: float32 rounds those points onto the edges
def test_heaviside_edges():
    eps = 0.3
    for edge in (-eps, eps):
        assert float(ls.delta(edge, eps)) == 0.0
        assert float(ls.heaviside(edge * (1 + 1e-9), eps)) in (0.0, 1.0)
        assert abs(float(ls.heaviside(edge * (1 - 1e-9), eps)) - float(edge > 0)) < 1e-9


def test_delta_integral_and_partition_of_unity():
    for eps in (0.1, 0.37, 2.0):
        x = np.linspace(-eps, eps, 200001)
        # float32: each value of delta rounded (the trapezoid sum is float64): an ulp of the integral
        assert np.trapezoid(np.asarray(ls.delta(jnp.asarray(x), eps)), x) == pytest.approx(1.0, abs=EPS32)
    assert np.all(np.asarray(ls.delta(jnp.asarray([-1.0, -0.5, 0.5, 2.0]), 0.5)) == 0)
    # translates by a spacing Delta with eps / Delta in {1, 1.5, 2, 2.5}: sum = 1 / Delta, any offset
    for ratio in (1.0, 1.5, 2.0, 2.5):
        d, m = 0.1, np.arange(-40, 41)
        for off in np.linspace(0, 1, 7):
            s = float(jnp.sum(ls.delta(jnp.asarray((m + off) * d), ratio * d))) * d
            assert s == pytest.approx(1.0, abs=8 * EPS32)  # float32: a sum of <= 6 rounded values


# ------------------------------------------------------------------ gradient


@pytest.mark.parametrize("order", [2, 4])
def test_gradient_exact_for_quadratics_2d_3d(order):
    h = 0.1
    g2 = Grid((9, 7), (0.0, 0.3), (0.9, 1.0), "unbounded")
    X, Y = g2.mesh()
    f = 1 + 2 * X - 3 * Y + X * X - 0.5 * X * Y + 2 * Y * Y
    gx, gy = grad_jit(jnp.asarray(f), h, order)
    # float32: the stencil's |weights| (<= 18/12) times the rounding of f, over h (twice for the one-sided edges)
    fd32 = 8 * EPS32 * np.max(np.abs(f)) / h
    np.testing.assert_allclose(gx, 2 + 2 * X - 0.5 * Y, atol=fd32)
    np.testing.assert_allclose(gy, -3 - 0.5 * X + 4 * Y, atol=fd32)
    g3 = Grid((6, 5, 5), 0.0, (0.6, 0.5, 0.5), "unbounded")
    X, Y, Z = g3.mesh()
    G = grad_jit(jnp.asarray(X * Y + Z * Z), h, order)
    assert G.shape == (3, 6, 5, 5)
    np.testing.assert_allclose(G, np.stack([Y, X, 2 * Z]), atol=8 * EPS32 * np.max(np.abs(X * Y + Z * Z)) / h)


@pytest.mark.x64  # the error at n = 80 (~1e-8) is below float32's round-off of the differences (~eps / h = 5e-6)
def test_gradient_fourth_order_inside():
    errs = []
    for n in (40, 80):
        x = np.arange(n) * (2.0 / n)
        X, Y = np.meshgrid(x, x, indexing="ij")
        g = grad_jit(jnp.asarray(np.sin(X) * np.cos(Y)), 2.0 / n, 4)
        errs.append(np.abs(np.asarray(g[0]) - np.cos(X) * np.cos(Y))[2:-2, 2:-2].max())
    assert math.log2(errs[0] / errs[1]) > 3.8


# ------------------------------------------------------------------ perimeters


# mean |rel. error| bounds at h = 0.05 and 0.025 (measured: smereka 5e-4, 3e-4;
# regularized 4e-4, 4e-6; renormalized 5e-4, 1.2e-4; bspline5 1.6e-6, 1.2e-7)
BOUNDS = {
    "smereka": (2e-3, 8e-4),
    "regularized": (2e-3, 8e-4),
    "renormalized": (2e-3, 4e-4),
    "bspline5": (1e-5, 1e-6),
    "bspline5c": (1e-5, 2e-6),
    "cosine": (2e-3, 8e-4),
}


def test_circle_perimeter_converges():
    R = 0.8
    errs = {label: [] for label in CONFIGS}
    for h in (0.1, 0.05, 0.025):
        for label, p in all_perimeters(R - circle_radius(h), h).items():
            errs[label].append(abs(float(p) / (2 * math.pi * R) - 1))
    for label, e in errs.items():
        assert e[0] < 5e-3, (label, e)
        assert e[1] < BOUNDS[label][0] and e[2] < BOUNDS[label][1], (label, e)


def test_sphere_area_3d():
    R, c = 0.9, np.array([0.013, -0.021, 0.007])
    out = {}
    for h in (0.1, 0.05):
        g = Grid((int(round(2.6 / h)),) * 3, -1.3, 1.3, "unbounded")
        X, Y, Z = g.mesh()
        phi = jnp.asarray(R - np.sqrt((X - c[0]) ** 2 + (Y - c[1]) ** 2 + (Z - c[2]) ** 2))
        for label, p in all_perimeters(phi, h).items():
            out.setdefault(label, []).append(abs(float(p) / (4 * math.pi * R * R) - 1))
    for label in ("smereka", "regularized", "renormalized", "bspline5c"):
        e1, e2 = out[label]
        assert e2 < e1 and e2 < 3e-3, (label, e1, e2)
    # renormalized (cubic B-spline): second order, bias K sigma^2 of the Gaussian curvature
    assert out["renormalized"][0] / out["renormalized"][1] > 3.0
    # the zero-second-moment kernel removes that bias
    assert out["bspline5c"][1] < 1e-5


def test_surface_integral_of_a_function():
    # int_circle x^2 ds = pi R^3 (circle centred at CENTRE: shift the integrand). The
    # integrand varies across the interface, so the kernel's variance biases the
    # B-splines at O(h^2); the zero-second-moment kernel does not have that bias.
    R, h = 0.8, 0.025
    g = Grid((96, 96), -1.2, 1.2, "unbounded")
    X, _ = g.mesh()
    f = jnp.asarray((X - CENTRE[0]) ** 2)
    exact = math.pi * R**3
    err = {}
    for kernel in ("bspline5", "bspline5c"):
        d = jax.jit(lambda q, k=kernel: ls.renormalized_delta(q, h, kernel=k, order=4))(R - circle_radius(h))
        err[kernel] = abs(float(ls.surface_integral(f, d, h)) / exact - 1)
    assert err["bspline5c"] < 1e-5 < err["bspline5"] < 1e-2, err


# ------------------------------------------------------------------ jit / vmap / grad


@pytest.mark.parametrize("label", ["regularized", "renormalized", "bspline5", "smereka"])
def test_grad_of_perimeter_wrt_radius(label):
    h = 0.05
    r = circle_radius(h)
    f = jax.jit(jax.grad(lambda R: perim(label, R - r, h)))
    g = float(f(0.8))
    assert math.isfinite(g)
    # the smooth deltas give d(2 pi R)/dR; Smereka's is only piecewise smooth in R
    tol = 0.2 if label == "smereka" else (0.05 if label == "regularized" else 1e-3)
    assert g / (2 * math.pi) == pytest.approx(1.0, abs=tol)


def test_vmap_over_radii_and_jit():
    h = 0.05
    r = circle_radius(h)
    radii = jnp.asarray([0.5, 0.7, 0.9])
    p = jax.jit(jax.vmap(lambda R: ls.perimeter(R - r, h)))(radii)
    np.testing.assert_allclose(p, 2 * np.pi * np.asarray(radii), rtol=2e-3)
    # a batch of 2-D level sets (a 3-D array) under vmap stays 2-D per example
    # a traced width is not checked but differentiable
    ge = jax.jit(jax.grad(lambda e: ls.perimeter(0.7 - r, h, "regularized", eps=e)))(0.075)
    assert np.isfinite(float(ge))
    phis = jnp.stack([R - r for R in (0.5, 0.7)])
    d = jax.vmap(lambda q: ls.smereka_delta(q, h))(phis)
    assert d.shape == phis.shape


@pytest.mark.parametrize("label", list(CONFIGS))
def test_gradient_safe_where_grad_phi_vanishes(label):
    h = 0.1
    base = jnp.zeros((8, 8))

    def f(c):  # phi = c: |grad phi| = 0 everywhere, and phi = 0 itself at c = 0
        return perim(label, base + c, h)

    vg = jax.jit(jax.value_and_grad(f))
    for c in (0.0, 0.05):
        v, g = vg(c)
        assert abs(float(v)) < 8 * EPS32  # one-sided edge differences of a constant: round-off (of a unit length)
        assert np.isfinite(float(g))


# ------------------------------------------------------------------ errors


def test_errors():
    phi = 0.5 - circle_radius(0.1)
    with pytest.raises(ValueError, match=r"method='bogus'.*allowed values are \('smereka', 'regularized'"):
        ls.perimeter(phi, 0.1, "bogus")
    with pytest.raises(ValueError, match="a smoothing width below the grid spacing"):
        ls.regularized_surface_delta(phi, 0.1, eps=0.05)
    with pytest.raises(ValueError, match="a smoothing width below the grid spacing"):
        ls.perimeter(phi, 0.1, "renormalized", kernel="cosine", eps=0.09)
    with pytest.raises(ValueError, match="kernel='gauss'"):
        ls.renormalized_delta(phi, 0.1, kernel="gauss")
    with pytest.raises(ValueError, match="only the 'cosine' kernel takes a width"):
        ls.renormalized_delta(phi, 0.1, kernel="bspline3", eps=0.2)
    with pytest.raises(ValueError, match="order=3"):
        ls.gradient(phi, 0.1, 3)
    with pytest.raises(ValueError, match="2-D or 3-D"):
        ls.smereka_delta(jnp.zeros(10), 0.1)
    with pytest.raises(ValueError, match="h=0"):
        ls.regularized_surface_delta(phi, 0.0, eps=0.2)
    with pytest.raises(ValueError, match="h=-0.1"):
        ls.smereka_delta(phi, -0.1)
