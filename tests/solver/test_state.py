"""The state's exact clock: t = t0 + n dt from an integer step count, not a float32 running sum."""

import math

import jax
import jax.numpy as jnp
import pytest

import jvortex as jv
from jvortex.bodies.shapes import Circle
from jvortex.solver.state import Clock, advance_clock


def _clock(t0=0.0):
    return Clock(jnp.float32(t0), jnp.int32(0), jnp.float32(0))


def test_100000_float32_steps_land_on_the_exact_time():
    """After 100,000 float32 steps of 1e-3 the clock reads float32(100000 * dt) to one rounding; a running
    sum (what State.t used to be) is off by about 0.04."""
    dt, n = jnp.float32(1e-3), 100_000

    def body(i, c):
        clock, t, naive = c
        clock, t = advance_clock(clock, t, dt)
        return clock, t, naive + dt

    clock, t, naive = jax.jit(lambda: jax.lax.fori_loop(0, n, body, (_clock(), jnp.float32(0), jnp.float32(0))))()
    exact = n * float(dt)  # 100.0000047...: the float32 dt itself is not 1e-3
    assert abs(float(t) - exact) <= 1e-5, float(t)  # one float32 ulp at 100 is 7.6e-6
    assert abs(float(naive) - exact) > 1e-2  # the running sum drifts: the test can tell them apart
    assert int(clock.n) == n


def test_clock_restarts_when_dt_changes_or_t_is_set():
    clock, t = advance_clock(_clock(), jnp.float32(0), jnp.float32(0.1))
    clock, t = advance_clock(clock, t, jnp.float32(0.1))
    assert float(t) == pytest.approx(0.2) and int(clock.n) == 2
    clock, t = advance_clock(clock, t, jnp.float32(0.25))  # a new dt: the origin moves to 0.2
    assert float(clock.t0) == pytest.approx(0.2) and int(clock.n) == 1 and float(t) == pytest.approx(0.45)
    clock, t = advance_clock(clock, jnp.float32(5.0), jnp.float32(0.25))  # the time set by hand
    assert float(t) == pytest.approx(5.25) and int(clock.n) == 1


def test_a_prescribed_motion_is_read_at_the_exact_time():
    """An oscillating body after 5,000 float32 steps is where its motion puts it at n dt."""
    h = 1 / 8
    grid = jv.Grid((32, 32), -2.0, -2.0 + 32 * h, "periodic")
    cfg = jv.Config(grid)
    body = jv.Body(Circle(jnp.asarray(0.5)), jv.Oscillating(jnp.zeros(2), jnp.asarray([0.1, 0.0]), 0.37))
    p = jv.make_params(0.01, 1e-3, bodies=(body,), dtype=jnp.float32)
    state = jv.init_state(cfg, jnp.zeros(grid.shape, jnp.float32), bodies=p.bodies)
    step = jax.jit(jv.make_step(cfg))
    # the motion stage alone (5,000 full steps are not needed to test the clock): scan the step's motion
    from jvortex.solver import config as C
    from jvortex.solver import stages

    advance = stages.make_motion_stage(cfg, C.operators(cfg))
    final = jax.jit(lambda s: jax.lax.fori_loop(0, 5000, lambda i, s: advance(s, p), s))(state)
    t = 5000 * float(p.dt)
    assert float(final.t) == pytest.approx(t, abs=1e-6)
    want = 0.1 * math.sin(2 * math.pi * 0.37 * t)
    assert float(final.poses.position[0, 0]) == pytest.approx(want, abs=1e-6)
    # and a real step agrees with the motion stage on the clock
    one = step(state, p)
    assert float(one.t) == float(p.dt) and int(one.step) == 1
