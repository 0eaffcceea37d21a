"""Implicit Brinkman penalization: accuracy, momentum/impulse budgets, forces, gradients, errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import EPS32

import jvortex as jv
from jvortex import solver
from jvortex.bodies import motions
from jvortex.bodies.fields import make_body_fields
from jvortex.bodies.shapes import Circle
from jvortex.core import diagnostics


def penalizer(grid, smoothing=1.5, shift=1.0):
    """``pen(u, bodies, t, lam, dt)``: one penalization update of prescribed bodies at time t (their fields
    from jvortex.bodies.fields, as the step computes them)."""
    fields = make_body_fields(grid, smoothing, shift)
    pen = jv.make_penalization(grid)

    def apply(u, bodies, t, lam, dt):
        f = fields(tuple(bodies), motions.poses(tuple(bodies), t, u.dtype, ndim=grid.ndim), t, u.dtype)
        return pen(u, f, lam, dt)

    return apply


def _grid(n=64, m=48, h=1 / 16):
    return jv.Grid((n, m), (-1.5, -1.5), (-1.5 + n * h, -1.5 + m * h), "unbounded")


def _inside(grid, r):
    X, Y = grid.mesh()
    return X**2 + Y**2 < r**2


def _slip_after_update(h, iterations):
    n = int(round(3 / h))
    grid = jv.Grid((n, n), -1.5, -1.5 + n * h, "unbounded")
    V = jnp.array([1.0, 0.5])
    body = jv.Body(Circle(jnp.asarray(0.5)), jv.ConstantVelocity(jnp.zeros(2), V))
    cfg = jv.Config(grid)
    p = jv.make_params(0.01, 0.01, bodies=(body,), lam=1e6)
    st = solver.enforce_bodies(cfg, jv.init_state(cfg, jnp.zeros(grid.shape), bodies=p.bodies), p, iterations)
    u = np.asarray(solver.operators(cfg).velocity(st.omega))
    deep = _inside(grid, 0.2)
    return max(float(np.max(np.abs(u[k][deep] - float(V[k])))) for k in range(2)) / float(jnp.linalg.norm(V))


def test_translating_body_velocity_inside_converges():
    """Body moving at V in fluid at rest. One update leaves about half the slip (only the
    solenoidal part of u_lambda - u acts); the iterated update drives the velocity solved
    from the vorticity to V inside the body up to a discretisation floor that falls as h^2."""
    one = _slip_after_update(1 / 32, 1)
    assert 0.3 < one < 0.7
    coarse, fine = _slip_after_update(1 / 16, 16), _slip_after_update(1 / 32, 16)
    assert fine < 1e-2 and coarse / fine > 3, (coarse, fine)


def test_penalized_velocity_is_rigid_where_mask_is_one():
    from jvortex.bodies.penalization import penalized_velocity

    rng = np.random.default_rng(0)
    u = jnp.asarray(rng.normal(size=(2, 8, 8)))
    chi = jnp.asarray(rng.uniform(size=(8, 8))).at[:4].set(1.0)
    ubar = jnp.asarray(rng.normal(size=(2, 8, 8)))
    # float32: u_lambda = (u + lam dt chi ubar) / (1 + lam dt chi) is rounded at an ulp of |ubar| (~3 here), so the
    # slip u_lambda - ubar is resolved down to a few ulp of it: the slip 1 / (1 + lam dt) is checked for
    # lam dt = 1e2 and 1e4; at 1e6 and 1e10 it is below round-off and only rigidity (and finiteness) is checked
    atol = 8 * EPS32 * float(jnp.max(jnp.abs(ubar)) + jnp.max(jnp.abs(u)))
    for lam_dt in (1e2, 1e4, 1e6, 1e10):
        ul = penalized_velocity(u, [chi], [ubar], lam_dt)
        assert np.all(np.isfinite(np.asarray(ul)))
        np.testing.assert_allclose(ul[:, :4] - ubar[:, :4], (u[:, :4] - ubar[:, :4]) / (1 + lam_dt),
                                   rtol=16 * EPS32, atol=atol)
        # between: a convex combination of u and ubar
        w = lam_dt * chi / (1 + lam_dt * chi)
        np.testing.assert_allclose(ul, (1 - w) * u + w * ubar, rtol=16 * EPS32, atol=atol)


@pytest.mark.x64
def test_penalization_adds_no_circulation_and_its_impulse_is_the_force():
    """The curl of a compactly supported field has zero circulation, and its impulse
    change is -F dt exactly (2-D: I(curl v) = int v)."""
    grid = _grid()
    pen = penalizer(grid, 1.5)
    body = jv.Body(Circle(jnp.asarray(0.5)), jv.Fixed(jnp.array([0.1, -0.05])))
    rng = np.random.default_rng(3)
    u = jnp.asarray(rng.normal(size=(2,) + grid.shape)) + jnp.array([1.0, 0.0])[:, None, None]
    dt = 0.01
    d_omega, F, _ = pen(u, (body,), 0.0, jnp.asarray(1e8), jnp.asarray(dt))
    X, Y = grid.mesh()
    dI = np.array([np.sum(Y * d_omega), -np.sum(X * d_omega)]) * grid.h**2
    assert abs(float(jnp.sum(d_omega))) * grid.h**2 < 1e-12
    np.testing.assert_allclose(dI, -np.asarray(F[0]) * dt, rtol=1e-10, atol=1e-12)


def test_step_forces_match_vortical_impulse():
    """Over a short impulsive start, momentum exchange and the impulse formula agree."""
    grid = jv.Grid((96, 64), (-1.5, -2.0), (-1.5 + 96 / 16, 2.0), "unbounded")
    cfg = jv.Config(grid)
    body = jv.Body(Circle(jnp.asarray(0.5)), jv.Fixed(jnp.zeros(2)))
    p = jv.make_params(0.01, 0.02, (1.0, 0.0), bodies=(body,))
    st = solver.enforce_bodies(cfg, jv.init_state(cfg, jnp.zeros(grid.shape), bodies=p.bodies), p)
    _, traj = jv.simulate(cfg, st, p, 40, 10, save_fields=False)
    h = traj.history
    t = np.asarray(h["t"])
    I = np.asarray(h["impulse"])
    I0 = np.asarray(diagnostics.impulse(grid, st.omega))
    tm, f_imp = jv.impulse_force(np.concatenate([[0.0], t]), np.concatenate([I0[None], I]))
    f_pen = np.asarray(h["force"])[:, 0, 0]
    # the penalization force of step n (at t^n) drives the impulse change of that step
    np.testing.assert_allclose(f_imp[10:, 0], f_pen[10:], rtol=0.03)


def test_outflow_damping_records_removed_impulse():
    grid = jv.Grid((64, 64), -2.0, 2.0, "unbounded")
    cfg = jv.Config(grid, damping_width=8)
    X, Y = grid.mesh()
    w = np.exp(-((X - 1.55) ** 2 + Y**2) / 0.01)  # a blob in the band, clear of the edge
    p = jv.make_params(0.001, 0.01)
    st = jv.init_state(cfg, jnp.asarray(w))
    new = jax.jit(jv.make_step(cfg))(st, p)
    I = lambda s: np.asarray(diagnostics.impulse(grid, s.omega))  # noqa: E731
    assert float(jnp.sum(jnp.abs(new.omega))) < float(jnp.sum(jnp.abs(st.omega)))
    np.testing.assert_allclose(I(new) + np.asarray(new.impulse_sink), I(st), rtol=1e-6, atol=1e-9)


def _drag_after_steps(radius, lam, n=6):
    grid = _grid()
    cfg = jv.Config(grid)
    body = jv.Body(Circle(radius), jv.Fixed(jnp.zeros(2)))
    p = jv.make_params(0.02, 0.02, (1.0, 0.0), bodies=(body,), lam=lam)
    st = jv.init_state(cfg, jnp.zeros(grid.shape), bodies=p.bodies)
    run = jv.make_simulate(cfg, n, n, save_fields=False)
    _, traj = run(st, p)
    return jnp.mean(traj.history["force"][1:, 0, 0])


@pytest.mark.x64
def test_drag_gradient_wrt_radius_and_lambda_matches_finite_differences():
    r0, lam0 = jnp.asarray(0.5), jnp.asarray(40.0)  # lam dt = 0.8: the drag depends on lam
    vg = jax.jit(jax.value_and_grad(_drag_after_steps, argnums=(0, 1)))  # one program for both (compilation dominates)
    g_r, g_l = vg(r0, lam0)[1]

    def f(r, lam):
        return vg(r, lam)[0]

    er, el = 1e-5, 1e-3
    fd_r = (f(r0 + er, lam0) - f(r0 - er, lam0)) / (2 * er)
    fd_l = (f(r0, lam0 + el) - f(r0, lam0 - el)) / (2 * el)
    assert np.isfinite(float(g_r)) and abs(float(fd_r)) > 1e-3
    assert float(g_r) == pytest.approx(float(fd_r), rel=1e-5)
    assert float(g_l) == pytest.approx(float(fd_l), rel=1e-5)


def test_bad_bodies_are_refused():
    grid = _grid()
    cfg = jv.Config(grid)
    with pytest.raises(ValueError, match="edge of the box"):
        jv.init_state(cfg, jnp.zeros(grid.shape), bodies=(jv.Body(Circle(0.5), jv.Fixed(jnp.array([-1.3, 0.0]))),))
    with pytest.raises(ValueError, match="grid points across"):
        jv.init_state(cfg, jnp.zeros(grid.shape), bodies=(jv.Body(Circle(0.1), jv.Fixed(jnp.zeros(2))),))
    with pytest.raises(ValueError, match="lam="):
        jv.make_params(0.01, 0.1, bodies=(jv.Body(Circle(0.5), jv.Fixed(jnp.zeros(2))),), lam=float("inf"))
    with pytest.raises(ValueError, match="lam="):
        jv.make_params(0.01, 0.1, lam=-1.0)
    with pytest.raises(ValueError, match="bodies\\[0\\]"):
        jv.make_params(0.01, 0.1, bodies=(Circle(0.5),))
    with pytest.raises(ValueError, match="smoothing="):
        jv.Config(grid, smoothing=0.5)
    with pytest.raises(ValueError, match="damping_width="):
        jv.Config(jv.Grid((32, 32), 0.0, 1.0, "periodic"), damping_width=4)
    with pytest.raises(ValueError, match="penalization_iterations="):
        jv.Config(grid, penalization_iterations=0)
    body = jv.Body(Circle(0.5), jv.Fixed(jnp.zeros(2)))
    p = jv.make_params(0.01, 0.1, bodies=(body,))
    with pytest.raises(ValueError, match="init_state"):
        jv.make_step(cfg)(jv.init_state(cfg, jnp.zeros(grid.shape)), p)


@pytest.mark.x64  # compares float32 with float64
def test_mask_is_accurate_in_float32_tail():
    """lam*dt ~ 1e6 multiplies the mask's outer tail: float32 must keep it to relative precision."""
    r = np.linspace(-1.0, -0.9, 1001).astype(np.float32)  # compare at the same (float32) points
    h32 = np.asarray(jv.levelset.heaviside(jnp.asarray(r, jnp.float32), 1.0), float)
    h64 = np.asarray(jv.levelset.heaviside(jnp.asarray(r, jnp.float64), 1.0))
    assert np.all(h32 >= 0)
    m = h64 > 1e-30
    assert np.max(np.abs(h32[m] - h64[m]) / h64[m]) < 1e-5


@pytest.mark.x64  # compares float32 with float64
def test_moving_body_force_is_the_same_in_float32_and_float64():
    grid = _grid()
    pen = penalizer(grid, 1.5)
    body = jv.Body(Circle(jnp.asarray(0.5)), jv.Oscillating(jnp.zeros(2), jnp.array([0.4, 0.0]), 0.5))
    rng = np.random.default_rng(1)
    u = 0.3 * rng.normal(size=(2,) + grid.shape)
    out = {}
    for dt in (jnp.float32, jnp.float64):
        _, F, M = pen(jnp.asarray(u, dt), (body,), jnp.asarray(0.1, dt), jnp.asarray(1e8, dt), jnp.asarray(0.01, dt))
        out[dt] = np.asarray(F, float)
    np.testing.assert_allclose(out[jnp.float32], out[jnp.float64], rtol=1e-4, atol=1e-4 * np.abs(out[jnp.float64]).max())


def test_interior_inertia_of_an_off_centre_rotating_body():
    """Fluid moving rigidly with the body (no slip): the force is the rate of change of the
    interior momentum, here the centripetal -Omega^2 m for a mask centroid off the axis."""
    grid = _grid(96, 96)
    pen = penalizer(grid, 1.5)
    Om = 1.3
    shape = jv.shapes.Transformed(Circle(jnp.asarray(0.4)), jnp.array([0.6, 0.0]))
    body = jv.Body(shape, jv.Rotating(jnp.array([1.0, 1.5]), Om, 0.0))
    x = jnp.stack([jnp.asarray(m) for m in grid.mesh()], axis=-1)
    u = motions.rigid_velocity(body, x, 0.0)
    _, F, M = pen(u, (body,), jnp.asarray(0.0), jnp.asarray(1e8), jnp.asarray(0.01))
    chi = jv.levelset.heaviside(motions.level_set(body, x, 0.0) - 1.5 * grid.h, 1.5 * grid.h)
    m = np.array([float(jnp.sum(chi * (x[..., k] - [1.0, 1.5][k]))) for k in range(2)]) * grid.h**2
    assert np.linalg.norm(m) > 0.1
    np.testing.assert_allclose(np.asarray(F[0]), -Om**2 * m, rtol=1e-6, atol=1e-9)
    assert abs(float(M[0])) < 1e-9  # constant rotation, no acceleration: no torque


def test_oscillating_body_force_matches_impulse_budget():
    """Force (momentum exchange + interior inertia) against -dI/dt + |S| dV/dt, step by step."""
    grid = _grid(96, 64)
    cfg = jv.Config(grid)
    body = jv.Body(Circle(jnp.asarray(0.5)), jv.Oscillating(jnp.array([0.5, 0.0]), jnp.array([0.3, 0.0]), 0.5))
    p = jv.make_params(0.02, 0.02, bodies=(body,))
    st = jv.init_state(cfg, jnp.zeros(grid.shape), bodies=p.bodies)
    _, traj = jv.simulate(cfg, st, p, 30, 30, save_fields=False)
    h = traj.history
    t = np.asarray(h["t"])
    _, f_imp = jv.impulse_force(np.concatenate([[0.0], t]), np.concatenate([np.zeros((1, 2)), np.asarray(h["impulse"])]))
    a = np.array([float(motions.acceleration(body, tn)[0][0]) for tn in t - 0.02])
    area = np.pi * 0.5**2
    f_pen = np.asarray(h["force"])[:, 0, 0]
    np.testing.assert_allclose(f_pen[5:], f_imp[5:, 0] + area * a[5:], rtol=0.05, atol=0.02 * np.abs(f_pen).max())
