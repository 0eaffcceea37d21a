"""Tests of jvortex.bodies.collisions: the 1-D collision model of Coquerelle & Cottet (2008), eqs. 20-21.

The 1-D model's checks are below float32 round-off (E1 to 1e-14, energy to 1e-6 over a rebound, time
reversibility to 1e-9, gradients against finite differences), so they run in float64 (``x64``), as does the
check that float32 inputs stay float32 with x64 on; the level-set force on the grid runs in float32.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.special
from conftest import EPS32

from jvortex.bodies import collisions as col

# The collision of section 2.2.1: from x0 = 1 towards the wall at unit speed.
X0, V0, EPS = 1.0, -1.0, 0.05
REBOUND = 0.75  # x*/eps, in the requested range 0.5 ... 1
TAU = EPS / abs(V0)  # collision time


def _kappa(rebound=REBOUND, v0=V0):
    return float(col.stiffness(v0, col.coefficient_for_rebound(rebound)))


def _refined_minimum(x):
    """The vertex of the parabola through the smallest sample of ``x`` and its two neighbours.

    Pure data interpolation (no model formula): removes the O(dt^2) error of the sampled minimum.
    """
    x = np.asarray(x)
    i = int(np.argmin(x))
    assert 0 < i < x.size - 1, "the minimum must be inside the trajectory"
    a, b, c = x[i - 1], x[i], x[i + 1]
    return b - 0.125 * (c - a) ** 2 / (a - 2 * b + c)


def _refined_minimum_jax(x):
    """Differentiable version of :func:`_refined_minimum` (the index is fixed by the primal)."""
    i = jnp.argmin(x)
    a, b, c = x[i - 1], x[i], x[i + 1]
    return b - 0.125 * (c - a) ** 2 / (a - 2 * b + c)


# ----------------------------------------------------------------------------
# E1 and its inverse
# ----------------------------------------------------------------------------


@pytest.mark.x64
def test_exp1_matches_scipy():
    z = np.concatenate([np.logspace(-250, -1, 40), np.linspace(0.05, 6.0, 120), np.logspace(0.8, 2.8, 30)])
    got = np.asarray(col.exp1(z))
    assert got.dtype == np.float64
    np.testing.assert_allclose(got, scipy.special.exp1(z), rtol=1e-14)
    # limits and domain
    np.testing.assert_array_equal(np.asarray(col.exp1(np.array([0.0, np.inf]))), [np.inf, 0.0])
    assert np.isnan(col.exp1(-1.0))
    # float32 in, float32 out
    z32 = np.linspace(0.05, 20.0, 50, dtype=np.float32)
    got32 = col.exp1(z32)
    assert got32.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(got32), scipy.special.exp1(z32.astype(float)), rtol=2e-5)
    # derivative rule: E1'(z) = -exp(-z)/z, and second derivative by the rule too
    zs = np.array([0.01, 0.7, 2.0, 2.5, 15.0])
    d1 = jax.vmap(jax.grad(col.exp1))(zs)
    np.testing.assert_allclose(d1, -np.exp(-zs) / zs, rtol=1e-14)
    d2 = jax.vmap(jax.grad(jax.grad(col.exp1)))(zs)
    np.testing.assert_allclose(d2, np.exp(-zs) * (1 / zs + 1 / zs**2), rtol=1e-13)


@pytest.mark.x64
def test_exp1_inverse_round_trip_and_derivative():
    y = np.logspace(-300, 2.5, 200)
    z = np.asarray(col.exp1_inverse(y))
    assert np.all(np.diff(z) < 0)  # E1 is decreasing, so is its inverse
    back = np.asarray(col.exp1(z))
    assert np.max(np.abs(back / y - 1)) < 1e-12
    # asymptotics: z ~ exp(-gamma - y) for large y, z ~ ln(1/y) - ln ln(1/y) for small y
    np.testing.assert_allclose(col.exp1_inverse(40.0), math.exp(-np.euler_gamma - 40.0), rtol=1e-12)
    assert abs(float(col.exp1_inverse(1e-200)) / (math.log(1e200) - math.log(math.log(1e200))) - 1) < 0.01
    np.testing.assert_array_equal(np.asarray(col.exp1_inverse(np.array([np.inf, 0.0]))), [0.0, np.inf])
    assert np.isnan(col.exp1_inverse(-1.0))
    # implicit-function derivative against central differences
    ys = np.array([1e-6, 0.05, 0.7, 3.0, 12.0])
    h = 1e-6 * ys
    fd = (np.asarray(col.exp1_inverse(ys + h)) - np.asarray(col.exp1_inverse(ys - h))) / (2 * h)
    np.testing.assert_allclose(jax.vmap(jax.grad(col.exp1_inverse))(ys), fd, rtol=1e-7)
    assert col.exp1_inverse(np.float32(0.3)).dtype == jnp.float32


@pytest.mark.x64
def test_rebound_coefficient_helpers():
    ratios = np.array([0.25, 0.5, 0.75, 1.0, 2.0])
    c = col.coefficient_for_rebound(ratios)
    np.testing.assert_allclose(col.rebound_ratio(c), ratios, rtol=1e-13)
    np.testing.assert_allclose(c, 0.5 / scipy.special.exp1(ratios), rtol=1e-14)
    assert math.isclose(col.DEFAULT_STIFFNESS, float(col.coefficient_for_rebound(col.DEFAULT_REBOUND)), rel_tol=1e-14)
    # kappa = c v^2 puts a far-away point's turning point at ratio * eps, whatever v and eps
    for v, eps in ((-0.3, 0.01), (-2.0, 0.2), (5.0, 1.0)):
        kappa = col.stiffness(v, rebound=0.6)
        np.testing.assert_allclose(kappa, float(col.coefficient_for_rebound(0.6)) * v * v, rtol=1e-14)
        np.testing.assert_allclose(col.turning_point(1e3 * eps, v, kappa, eps) / eps, 0.6, rtol=1e-12)
    # exact version for a finite start
    c_exact = col.coefficient_for_rebound(0.5, initial_ratio=3.0)
    kappa = col.stiffness(V0, c_exact)
    np.testing.assert_allclose(col.turning_point(3.0 * EPS, V0, kappa, EPS), 0.5 * EPS, rtol=1e-12)
    np.testing.assert_allclose(col.rebound_ratio(c_exact, initial_ratio=3.0), 0.5, rtol=1e-12)
    np.testing.assert_allclose(col.stiffness(2.0), col.DEFAULT_STIFFNESS * 4.0, rtol=1e-15)


# ----------------------------------------------------------------------------
# 1. energy conservation, elasticity, time reversibility; order of the schemes
# ----------------------------------------------------------------------------


@pytest.mark.x64
def test_simulate_conserves_energy_through_the_rebound():
    kappa = _kappa()
    dt = TAU / 100
    n = int(math.ceil(2.1 / dt))
    tr = col.simulate_1d(X0, V0, kappa, EPS, dt, n)
    assert tr.x.dtype == tr.v.dtype == tr.t.dtype == jnp.float64
    assert tr.x.shape == tr.v.shape == tr.t.shape == (n + 1,)
    np.testing.assert_allclose(tr.t[-1], n * dt, rtol=1e-14)
    x, v = np.asarray(tr.x), np.asarray(tr.v)
    # the point went in, turned once and came back out past x0
    i = int(np.argmin(x))
    assert 0 < i < n and x[i] < 2 * EPS
    assert np.all(v[: i - 1] < 0) and np.all(v[i + 2 :] > 0)
    assert x[-1] >= X0
    energy = np.asarray(col.energy(tr.x, tr.v, kappa, EPS))
    rel_err = np.max(np.abs(energy / energy[0] - 1))
    assert rel_err <= 1e-6
    # elastic: it leaves with the speed it came with
    assert abs(v[-1] - abs(V0)) <= 1e-6
    # time reversible: flip the velocity and run back to the start
    back = col.simulate_1d(x[-1], -v[-1], kappa, EPS, dt, n)
    assert abs(float(back.x[-1]) - X0) < 1e-9 and abs(float(back.v[-1]) + V0) < 1e-9


@pytest.mark.x64
@pytest.mark.parametrize("order", col.ORDERS)
def test_energy_error_has_the_documented_order(order):
    kappa = _kappa()
    errors = []
    fracs = (30, 60) if order == 4 else (100, 200)  # steps per collision time
    for frac in fracs:
        dt = TAU / frac
        tr = col.simulate_1d(X0, V0, kappa, EPS, dt, int(math.ceil(2.1 / dt)), order=order)
        e = np.asarray(col.energy(tr.x, tr.v, kappa, EPS))
        errors.append(np.max(np.abs(e / e[0] - 1)))
    observed = math.log(errors[0] / errors[1]) / math.log(fracs[1] / fracs[0])
    assert abs(observed - order) < 0.3


# ----------------------------------------------------------------------------
# 2. the simulated closest approach is the turning point of eq. 21
# ----------------------------------------------------------------------------


@pytest.mark.x64
def test_simulated_minimum_matches_turning_point():
    kappa = _kappa()
    dt = TAU / 100
    tr = col.simulate_1d(X0, V0, kappa, EPS, dt, int(math.ceil(1.3 / dt)))
    x_min = _refined_minimum(tr.x)
    x_star = float(col.turning_point(X0, V0, kappa, EPS))
    assert abs(x_min / x_star - 1) < 1e-6
    # and it is where the requested rebound puts it (x0 = 20 eps: E1(20) ~ 1e-10 is negligible)
    assert abs(x_star / EPS / REBOUND - 1) < 1e-8
    # a point moving away from the wall never comes closer than x0
    away = col.simulate_1d(X0, -V0, kappa, EPS, dt, 100)
    assert np.min(np.asarray(away.x)) == X0


# ----------------------------------------------------------------------------
# 3. the rebound distance scales as eps (from the simulation)
# ----------------------------------------------------------------------------


@pytest.mark.x64
def test_rebound_distance_scales_as_eps():
    coefficient = col.coefficient_for_rebound(REBOUND)
    kappa = float(col.stiffness(V0, coefficient))
    epss = np.array([0.01, 0.02, 0.04])
    dt, n = 2e-4, 6000  # dt <= tau/50 for every eps; t_end = 1.2 is past the turning time
    x_min = []
    for eps in epss:
        tr = col.simulate_1d(X0, V0, kappa, eps, dt, n)
        x_min.append(_refined_minimum(tr.x))
    slope = np.polyfit(np.log(epss), np.log(x_min), 1)[0]
    assert abs(slope - 1) < 0.02
    # without the v^2 scaling of kappa, a faster point comes closer (in units of eps)
    fast = col.simulate_1d(X0, 2 * V0, kappa, epss[1], dt / 2, n)
    assert _refined_minimum(fast.x) < 0.9 * x_min[1]


# ----------------------------------------------------------------------------
# 4. monotonicity, sign of the force, force = -dU/dx
# ----------------------------------------------------------------------------


@pytest.mark.x64
def test_turning_point_monotone_and_force_is_minus_potential_gradient():
    kappas = np.logspace(-3, 2, 30)
    x_star = np.asarray(col.turning_point(X0, V0, kappas, EPS))
    assert np.all(np.diff(x_star) > 0)  # x* decreases as kappa decreases
    assert np.all((x_star > 0) & (x_star < X0))
    assert float(col.turning_point(X0, V0, 0.0, EPS)) == 0.0  # no repulsion: it reaches the wall
    speeds = np.linspace(0.1, 3.0, 30)
    assert np.all(np.diff(np.asarray(col.turning_point(X0, -speeds, 1.0, EPS))) < 0)

    x = np.concatenate([np.logspace(-4, 0, 40) * EPS, np.linspace(EPS, 20 * EPS, 40)])
    kappa = 1.7
    f = col.repulsion(x, kappa, EPS)
    assert np.all(np.asarray(f) > 0)
    np.testing.assert_allclose(f, kappa / x * np.exp(-x / EPS), rtol=1e-13)
    dU = jax.vmap(jax.grad(col.potential), in_axes=(0, None, None))(x, kappa, EPS)
    np.testing.assert_allclose(dU, -f, rtol=1e-13)
    # the energy is conserved along the exact flow: dH/dt = v (v' + U') = 0 at any state
    xv, vv = 0.03, -0.4
    dH = jax.grad(col.energy, argnums=(0, 1))(xv, vv, kappa, EPS)
    np.testing.assert_allclose(dH[0] * vv + dH[1] * col.repulsion(xv, kappa, EPS), 0.0, atol=1e-13)


# ----------------------------------------------------------------------------
# 5. gradients against finite differences
# ----------------------------------------------------------------------------


@pytest.mark.x64
def test_simulation_gradients_match_finite_differences():
    kappa = _kappa()
    dt = TAU / 60
    n = int(math.ceil(2.1 / dt))

    def observables(v0, kappa, eps):
        """The end position and the (refined) closest approach of the simulated collision."""
        x = col.simulate_1d(X0, v0, kappa, eps, dt, n).x
        return jnp.stack([x[-1], _refined_minimum_jax(x)])

    args = (V0, kappa, EPS)
    jac = np.asarray(jax.jit(jax.jacrev(observables, argnums=(0, 1, 2)))(*args))  # (argument, observable)
    exact = jax.grad(col.turning_point, argnums=(1, 2, 3))(X0, *args)
    for k in range(3):
        h = 1e-5 * abs(args[k])
        plus = list(args)
        minus = list(args)
        plus[k] += h
        minus[k] -= h
        fd = (observables(*plus) - observables(*minus)) / (2 * h)
        np.testing.assert_allclose(jac[k][0], fd[0], rtol=1e-5)
        # the gradient of the simulated closest approach is the gradient of eq. 21
        np.testing.assert_allclose(jac[k][1], exact[k], rtol=1e-4)


@pytest.mark.x64
def test_turning_point_gradients_match_finite_differences():
    args = (0.2, -0.8, 0.9, EPS)  # x0 = 4 eps: the E1(x0/eps) term matters
    grads = jax.grad(col.turning_point, argnums=(0, 1, 2, 3))(*args)
    for k in range(4):
        h = 1e-6 * abs(args[k])
        plus = list(args)
        minus = list(args)
        plus[k] += h
        minus[k] -= h
        fd = (col.turning_point(*plus) - col.turning_point(*minus)) / (2 * h)
        np.testing.assert_allclose(grads[k], fd, rtol=1e-6)


@pytest.mark.x64
def test_float32_stays_float32():
    kappa = np.float32(_kappa())
    args = (np.float32(X0), np.float32(V0), kappa, np.float32(EPS))
    tr = col.simulate_1d(*args, np.float32(TAU / 30), 140)
    assert tr.x.dtype == tr.v.dtype == tr.t.dtype == jnp.float32
    assert col.turning_point(*args).dtype == jnp.float32
    np.testing.assert_allclose(col.turning_point(*args), REBOUND * EPS, rtol=1e-5)
    e = np.asarray(col.energy(tr.x, tr.v, *args[2:]), dtype=float)
    assert np.max(np.abs(e / e[0] - 1)) < 1e-4


@pytest.mark.x64
def test_jit_and_vmap():
    kappa = _kappa()
    tp = jax.jit(jax.vmap(col.turning_point, in_axes=(None, 0, None, None)))(X0, jnp.array([-0.5, -1.0]), kappa, EPS)
    np.testing.assert_allclose(tp[1], col.turning_point(X0, V0, kappa, EPS), rtol=1e-14)
    assert tp[0] > tp[1]
    sim = jax.jit(lambda v0: col.simulate_1d(X0, v0, kappa, EPS, TAU / 30, 50).x[-1])
    np.testing.assert_allclose(sim(V0), col.simulate_1d(X0, V0, kappa, EPS, TAU / 30, 50).x[-1], rtol=1e-14)
    # broadcast initial data
    tr = col.simulate_1d(jnp.array([1.0, 2.0]), V0, kappa, EPS, TAU / 30, 10)
    assert tr.x.shape == (11, 2) and tr.t.shape == (11,)


# ----------------------------------------------------------------------------
# 6. bad input
# ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: col.repulsion(0.1, 1.0, 0.0), r"eps=0\.0"),
        (lambda: col.repulsion(0.1, 1.0, -0.1), r"eps=-0\.1"),
        (lambda: col.potential(0.1, -1.0, 0.1), r"kappa=-1\.0.*>= 0"),
        (lambda: col.energy(0.1, math.nan, 1.0, 0.1), r"v=nan"),
        (lambda: col.turning_point(0.0, -1.0, 1.0, 0.1), r"x0=0\.0.*> 0"),
        (lambda: col.turning_point(1.0, -1.0, 1.0, np.array([0.1, -0.2])), r"eps=\[0\.1, -0\.2\]"),
        (lambda: col.turning_point(1.0, -1.0, -2.0, 0.1), r"kappa=-2\.0"),
        (lambda: col.simulate_1d(-1.0, -1.0, 1.0, 0.1, 1e-3, 10), r"x0=-1\.0"),
        (lambda: col.simulate_1d(1.0, -1.0, 1.0, 0.1, 0.0, 10), r"dt=0\.0.*> 0"),
        (lambda: col.simulate_1d(1.0, -1.0, 1.0, 0.1, 1e-3, 0), r"n_steps=0.*>= 1"),
        (lambda: col.simulate_1d(1.0, -1.0, 1.0, 0.1, 1e-3, 2.5), r"n_steps=2\.5"),
        (lambda: col.simulate_1d(1.0, -1.0, 1.0, 0.1, 1e-3, 10, order=3), r"order=3"),
        (lambda: col.simulate_1d(1.0, -1.0, 1.0, -0.1, 1e-3, 10), r"eps=-0\.1"),
        (lambda: col.stiffness(1.0, 2.0, rebound=1.0), r"coefficient=2\.0, rebound=1\.0"),
        (lambda: col.stiffness(1.0, 0.0), r"coefficient=0\.0"),
        (lambda: col.coefficient_for_rebound(-1.0), r"ratio=-1\.0"),
        (lambda: col.coefficient_for_rebound(2.0, initial_ratio=1.0), r"ratio=2\.0 with initial_ratio=1\.0"),
        (lambda: col.rebound_ratio(0.0), r"coefficient=0\.0"),
    ],
)
def test_bad_input_names_the_argument(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_tracers_are_not_checked():
    # inside jit the values are tracers: no error, the math just runs
    out = jax.jit(col.repulsion)(0.1, -1.0, 0.1)
    assert float(out) < 0
    assert jnp.isnan(jax.jit(col.turning_point)(1.0, -1.0, 1.0, -0.1))  # E1 of a negative number


# ---------------------------------------------------------------------------
# the level-set (distributed) force
# ---------------------------------------------------------------------------


def _two_discs(gap, n=96, L=4.0):
    import jvortex as jv
    from jvortex.bodies.motions import Body, Free, Kinematics, level_set

    grid = jv.Grid((n, n), (0.0, 0.0), (L, L), "unbounded")
    x = jnp.asarray(np.stack(grid.mesh(), axis=-1))
    R = 0.4
    X = jnp.array([[L / 2 - R - gap / 2, L / 2], [L / 2 + R + gap / 2, L / 2]])
    bodies = [Body(jv.shapes.Circle(R), Free(X[i], density=2.0)) for i in range(2)]
    kin = Kinematics(X, jnp.zeros(2), jnp.array([[0.5, 0.0], [-0.5, 0.0]]), jnp.zeros(2))
    phis = [level_set(b, x, 0.0) for b in bodies]
    eps = 2 * grid.h
    return col.level_set_collisions(phis, (True, True), kin, jnp.zeros((2, 2)), x, grid.cell_volume, grid.h,
                                           None, eps, col.LEVEL_SET_STIFFNESS, 1.5 * grid.h, [2.0, 2.0],
                                           jnp.zeros(2)), eps


def test_level_set_force_repels_equally_and_decays_with_the_gap():
    (acc_near, ang, kappa), eps = _two_discs(0.05)
    (acc_far, _, _), _ = _two_discs(0.3)
    assert float(acc_near[0, 0]) < 0 < float(acc_near[1, 0])  # pushed apart along the line of centres
    # equal and opposite; float32: each body's force is a sum over ~1e3 skin nodes of rounded terms, and the two sums
    # round differently: 64 ulp of the force (measured: 13 ulp)
    np.testing.assert_allclose(acc_near[0], -acc_near[1], rtol=0, atol=64 * EPS32 * abs(float(acc_near[0, 0])))
    assert abs(float(acc_near[0, 1])) < 1e-6 * abs(float(acc_near[0, 0]))
    assert abs(float(acc_far[0, 0])) < 1e-2 * abs(float(acc_near[0, 0]))  # short range
    np.testing.assert_allclose(ang, 0.0, atol=1e-6 * abs(float(acc_near[0, 0])))  # normal forces on discs: no torque
    # approaching at 1 (relative), out of range: kappa = c (v^2 + |g| eps) with g = 0
    (_, _, kappa_far), _ = _two_discs(1.0)
    np.testing.assert_allclose(kappa_far[0, 1], col.LEVEL_SET_STIFFNESS * 1.0, rtol=1e-3)
