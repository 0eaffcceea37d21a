"""Failures are errors: a stencil overflow, non-finite values or a traced body the grid cannot resolve
raise SimulationError (with step, time and Lagrangian CFL) from simulate, a user's jitted make_simulate,
ensembles, checkpointed and truncated rollouts and gradients; on_failure="flag" gives the raw record."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jvortex as jv
from jvortex.bodies.shapes import Circle
from jvortex.solver import errors
from jvortex.workflows import ensemble as ens

GRID = jv.Grid((32, 32), 0.0, 2 * math.pi, "periodic")
X, Y = GRID.mesh()
# every path compiles its own run: the single-stage (Euler) step keeps that cheap; the errors are the same
CFG = jv.Config(GRID, scheme="euler")
W0 = jnp.asarray(2 * np.sin(X) * np.sin(Y) + np.cos(2 * X + Y), jnp.float32)
STATE = jv.init_state(CFG, W0)
# max|u - mean u| ~ 1.5: a particle moves ~1.5 dt / h cells, so dt = 1.0 goes ~7.6 cells (max_shift is 2)
OVERFLOW_DT = 1.0
SAFE_DT = 0.05

OVERFLOW_MSG = r"particles moved further than max_shift=2 cells at step 1 \(t = 0, Lagrangian CFL [0-9.]+\)"
NONFINITE_MSG = r"the vorticity became non-finite at step \d+ \(t = [0-9.e+-]+, Lagrangian CFL"


def params(dt, nu=0.01):
    return jv.make_params(nu, dt, dtype=jnp.float32)


def test_simulate_raises_on_overflow_with_step_time_and_cfl():
    with pytest.raises(jv.SimulationError, match=OVERFLOW_MSG):
        jv.simulate(CFG, STATE, params(OVERFLOW_DT), 4)
    final, _ = jv.simulate(CFG, STATE, params(SAFE_DT), 4)  # the same run at a stable dt is fine
    assert not bool(final.failed)


def test_flag_mode_gives_the_raw_record():
    final, _ = jv.simulate(CFG, STATE, params(OVERFLOW_DT), 4, on_failure="flag")
    assert bool(final.overflow) and bool(final.failed)
    assert int(final.failure.code) == errors.OVERFLOW and int(final.failure.step) == 1
    # the Lagrangian CFL of the failing step: dt max|grad u| of its first velocity (>= 1 here)
    lcfl = jv.dt_limits(CFG, W0, 0.01, cfl=1.0)["lagrangian"]
    assert float(final.failure.cfl) == pytest.approx(OVERFLOW_DT / lcfl, rel=0.05)


def test_a_users_jitted_make_simulate_raises():
    run = jax.jit(jv.make_simulate(CFG, 4))
    with pytest.raises(Exception, match=OVERFLOW_MSG):
        jax.block_until_ready(run(STATE, params(OVERFLOW_DT)))
    with pytest.raises(jv.SimulationError, match=OVERFLOW_MSG), errors.reraise():
        jax.block_until_ready(run(STATE, params(OVERFLOW_DT)))


def test_non_finite_values_raise():
    """A negative viscosity (traced, so make_params cannot refuse it) makes the spectral diffusion blow up."""
    run = jax.jit(lambda nu: jv.make_simulate(CFG, 8)(STATE, jv.make_params(nu, SAFE_DT, dtype=jnp.float32)))
    with pytest.raises(jv.SimulationError, match=NONFINITE_MSG), errors.reraise():
        jax.block_until_ready(run(jnp.float32(-400.0)))
    final, _ = jax.jit(lambda nu: jv.make_simulate(CFG, 8, on_failure="flag")(
        STATE, jv.make_params(nu, SAFE_DT, dtype=jnp.float32)))(jnp.float32(-400.0))
    assert int(final.failure.code) == errors.NONFINITE
    assert not np.all(np.isfinite(np.asarray(final.omega)))  # not silently dropped


def test_gradients_raise():
    def loss(dt):
        final, _ = jv.make_simulate(CFG, 4)(STATE, jv.make_params(0.01, dt, dtype=jnp.float32))
        return jnp.sum(final.omega**2)

    g = jax.jit(jax.grad(loss))
    assert np.isfinite(float(g(jnp.float32(SAFE_DT))))
    with pytest.raises(jv.SimulationError, match=OVERFLOW_MSG), errors.reraise():
        jax.block_until_ready(g(jnp.float32(OVERFLOW_DT)))
    with pytest.raises(jv.SimulationError, match=OVERFLOW_MSG), errors.reraise():
        jax.block_until_ready(jax.jit(lambda dt: jax.jvp(loss, (dt,), (jnp.float32(1),))[1])(
            jnp.float32(OVERFLOW_DT)))


def test_checkpointed_and_truncated_rollouts_raise():
    run = jax.jit(jax.grad(lambda dt: jnp.sum(jv.make_simulate(CFG, 8, 4, checkpoint=2, truncate=4)(
        STATE, jv.make_params(0.01, dt, dtype=jnp.float32))[0].omega ** 2)))
    with pytest.raises(jv.SimulationError, match=OVERFLOW_MSG), errors.reraise():
        jax.block_until_ready(run(jnp.float32(OVERFLOW_DT)))


def test_ensembles_raise_and_name_the_member():
    run = ens.make_ensemble(CFG, 4, save_fields=False)
    batch = jv.Params(jnp.full(3, 0.01, jnp.float32), jnp.asarray([SAFE_DT, SAFE_DT, OVERFLOW_DT], jnp.float32),
                      jnp.zeros((3, 2), jnp.float32))
    with pytest.raises(jv.SimulationError, match=r"ensemble member 2 of 3"):
        run(STATE, batch)
    final, _ = ens.make_ensemble(CFG, 4, save_fields=False, on_failure="flag")(STATE, batch)
    np.testing.assert_array_equal(np.asarray(final.failed), [False, False, True])


def test_a_traced_body_too_thin_for_the_grid_raises_at_run_time():
    """Outside a trace init_state refuses a body with < 8 points across; under grad of its radius the
    same check runs with the simulation and raises."""
    h = 1 / 8
    grid = jv.Grid((48, 32), (-1.5, -2.0), (-1.5 + 48 * h, -2.0 + 32 * h), "unbounded")
    cfg = jv.Config(grid, scheme="euler")
    thin = jv.Body(Circle(jnp.asarray(0.2)), jv.Fixed(jnp.zeros(2)))
    with pytest.raises(ValueError, match="grid points across"):
        jv.init_state(cfg, jnp.zeros(grid.shape), bodies=(thin,))
    ok = jv.Body(Circle(jnp.asarray(0.5)), jv.Fixed(jnp.zeros(2)))
    state = jv.init_state(cfg, jnp.zeros(grid.shape, jnp.float32), bodies=(ok,))

    def drag(radius):
        p = jv.make_params(0.01, 0.05, (1.0, 0.0), bodies=(jv.Body(Circle(radius), jv.Fixed(jnp.zeros(2))),),
                           dtype=jnp.float32)
        return jv.make_simulate(cfg, 2, save_fields=False)(state, p)[1].history["force"][-1, 0, 0]

    g = jax.jit(jax.grad(drag))
    assert np.isfinite(float(g(jnp.float32(0.5))))
    with pytest.raises(jv.SimulationError, match=r"bodies\[0\]: only 3\.\d+ grid points across"), errors.reraise():
        jax.block_until_ready(g(jnp.float32(0.2)))


def test_a_traced_body_reaching_the_edge_raises_at_run_time():
    h = 1 / 8
    grid = jv.Grid((48, 32), (-1.5, -2.0), (-1.5 + 48 * h, -2.0 + 32 * h), "unbounded")
    cfg = jv.Config(grid, scheme="euler")
    state = jv.init_state(cfg, jnp.zeros(grid.shape, jnp.float32),
                          bodies=(jv.Body(Circle(jnp.asarray(0.5)), jv.Fixed(jnp.zeros(2))),))

    def run(x0):
        p = jv.make_params(0.01, 0.05, (1.0, 0.0), dtype=jnp.float32,
                           bodies=(jv.Body(Circle(jnp.asarray(0.5)), jv.Fixed(jnp.stack([x0, 0.0]))),))
        return jv.make_simulate(cfg, 1, save_fields=False)(state, p)[1].history["force"]

    with pytest.raises(jv.SimulationError, match=r"bodies\[0\]: the body reaches the edge"), errors.reraise():
        jax.block_until_ready(jax.jit(run)(jnp.float32(-1.25)))  # a node: 8 points across, but 0.25 over the edge


def test_simulate_checks_concrete_runs_on_the_host(monkeypatch):
    """With concrete inputs simulate's program holds no host callback (so JAX's persistent cache can keep it):
    the failure record is checked after the run, with the same message."""
    def no_callback(*args, **kwargs):
        raise AssertionError("raise_if_failed compiled into a concrete simulate")

    monkeypatch.setattr(errors, "raise_if_failed", no_callback)
    with pytest.raises(jv.SimulationError, match=OVERFLOW_MSG):
        jv.simulate(CFG, STATE, params(OVERFLOW_DT), 3)  # 3 steps: a program no other test has cached
    with pytest.raises(AssertionError, match="compiled into"):  # under a trace the check is compiled in
        jax.jit(lambda s: jv.simulate(CFG, s, params(SAFE_DT), 3)[0].omega)(STATE)
