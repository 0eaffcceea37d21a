"""Checkpointed and truncated rollouts (``make_simulate(checkpoint=..., truncate=...)``).

Checkpointing changes only what reverse mode stores: values and gradients must
match the plain loop to round-off (in float32, the default, they agree to the
tolerances below: the recomputed steps round as the stored ones did).
Truncation cuts the gradient at fixed steps and nothing else.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import EPS32

import jvortex as jv
from jvortex.bodies.shapes import Circle
from jvortex.solver import STEP_RESIDUALS, Checkpointing, checkpoint_plan

# the cheapest configuration to compile (compilation dominates these tests)
G16 = jv.Grid((16, 16), 0.0, 2 * math.pi)
CFG = jv.Config(G16, kernel="linear", scheme="euler", max_shift=1)
N, SAVE = 12, 6
# one body in a small periodic box: the forces, level set and penalization in the loop
GRID_B = jv.Grid((32, 32), 0.0, 2 * math.pi)
CFG_B = jv.Config(GRID_B, kernel="linear", scheme="euler", max_shift=1)


def _state(rng):
    X, Y = G16.mesh()
    w = np.sin(X) * np.cos(2 * Y) + 0.5 * np.cos(X + Y) + 0.05 * rng.standard_normal(G16.shape)
    return jv.init_state(CFG, jnp.asarray(w))


def _params(nu):
    return jv.make_params(nu, 0.05, (0.3, 0.1))


def _grads(ck, state, weight):
    run = jv.make_simulate(CFG, N, SAVE, checkpoint=ck)

    def loss(nu, omega0):
        final, traj = run(dataclasses.replace(state, omega=omega0), _params(nu))
        return (jnp.sum(final.omega**2) + jnp.sum(traj.diagnostics["enstrophy"]) + jnp.sum(traj.omega[0] * weight)
                + jnp.sum(traj.history["impulse"] * jnp.arange(N)[:, None]))

    value, g = jax.jit(jax.value_and_grad(loss, argnums=(0, 1)))(jnp.asarray(0.02), state.omega)
    return float(value), [np.asarray(x) for x in g]


@pytest.fixture(scope="module")
def plain_gradient():
    rng = np.random.default_rng(7)
    state = _state(rng)
    weight = jnp.asarray(rng.standard_normal(G16.shape))
    return state, weight, _grads(None, state, weight)


# two levels (every step inside segments of 3), and the prime splitting 1, 2, 6 (which includes the save segment)
@pytest.mark.parametrize("ck", [(1, 3), "binomial"])
def test_gradients_identical_across_checkpoint_policies(plain_gradient, ck):
    state, weight, (v0, g0) = plain_gradient
    assert np.max(np.abs(g0[1])) > 0 and g0[0] != 0
    v, g = _grads(ck, state, weight)
    assert v == pytest.approx(v0, rel=1e-13)
    for a, b, name in zip(g, g0, ("nu", "omega0")):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12 * np.max(np.abs(b)), err_msg=f"{ck}: {name}")


@pytest.mark.slow  # 17 s; the checkpoint policies' identical gradients run by default
def test_checkpointed_body_gradient():
    """With a body (forces, level set, penalization): the shape derivative of the mean drag through checkpoints."""
    X, Y = GRID_B.mesh()
    w = jnp.asarray(0.5 * np.exp(-((X - 4.5) ** 2 + (Y - 3.6) ** 2) / 0.3))

    def params(radius):
        body = jv.Body(Circle(radius), jv.Fixed(jnp.array([math.pi, math.pi])))
        return jv.make_params(0.01, 0.05, (1.0, 0.0), bodies=(body,), lam=1e6)

    state = jv.init_state(CFG_B, w, bodies=params(jnp.asarray(0.9)).bodies)
    grads = []
    for ck in (None, [1, 3]):  # a list is accepted
        run = jv.make_simulate(CFG_B, N, SAVE, save_fields=False, checkpoint=ck)

        def drag(radius, run=run):
            return jnp.mean(run(state, params(radius))[1].history["force"][:, 0, 0])

        grads.append(float(jax.jit(jax.grad(drag))(jnp.asarray(0.9))))
    assert grads[0] != 0
    np.testing.assert_allclose(grads[1], grads[0], rtol=1e-10)


def test_plans_and_memory_model():
    assert checkpoint_plan(2000, None, None) == Checkpointing(())
    assert checkpoint_plan(2000, 100, True) == Checkpointing((100,))
    assert checkpoint_plan(2000, None, 50) == Checkpointing((50,))
    # two levels, every step checkpointed inside segments of ~sqrt(T)
    nested = checkpoint_plan(2000, None, "nested")
    assert nested == Checkpointing((1, 40))
    assert nested.peak_states(2000) == 2000 / 40 + 40 / 1 + STEP_RESIDUALS
    assert nested.peak_states(2000) < Checkpointing((1,)).peak_states(2000) < Checkpointing(()).peak_states(2000)
    # nesting with save_every is respected
    with_saves = checkpoint_plan(2000, 100, "nested")
    assert len(with_saves.segments) == 2 and all(100 % c == 0 or c % 100 == 0 for c in with_saves.segments)
    assert Checkpointing.binomial(2000) == Checkpointing((1, 2, 4, 8, 16, 80, 400))
    assert Checkpointing.binomial(1024).segments == tuple(2**k for k in range(10))  # recursive bisection
    assert Checkpointing.binomial(1024).recomputations == 10
    assert Checkpointing.binomial(97) == Checkpointing((1,))  # a prime: every step
    assert Checkpointing.nested(97) == Checkpointing((1,))


@pytest.mark.parametrize("kwargs,match", [
    (dict(checkpoint=5), r"segment 5 does not divide n_steps=12.*nearest: 4 or 6"),
    (dict(checkpoint=4), r"do not nest \(n_steps=12, save_every=6.*\(4,\)"),
    (dict(checkpoint=(3, 2)), r"must increase"),
    (dict(checkpoint=(2, 3)), r"\(2 and 3 do not\)"),
    (dict(checkpoint=0), r"checkpoint=0: .*>= 1"),
    (dict(checkpoint=(1.5,)), r"integer >= 1"),
    (dict(checkpoint="revolve"), r"checkpoint='revolve'.*'nested' and 'binomial'"),
    (dict(checkpoint=2.0), r"checkpoint=2.0: expected"),
    (dict(truncate=5), r"truncate=5: .*divide n_steps=12 \(nearest: 4 or 6\)"),
    (dict(truncate=4), r"do not nest .*truncate=4"),
    (dict(truncate=0), r"truncate=0"),
])
def test_bad_checkpoint_and_truncate_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        jv.make_simulate(CFG, N, SAVE, **kwargs)


def test_truncated_backpropagation(rng):
    """truncate=K: the gradient of a loss on the final state is that of the last K steps alone."""
    state = _state(rng)
    K = 4
    trunc = jv.make_simulate(CFG, N, N, save_fields=False, truncate=K, checkpoint=(1, K))
    nu = jnp.asarray(0.02)

    def loss(nu, omega0):
        return jnp.sum(trunc(dataclasses.replace(state, omega=omega0), _params(nu))[0].omega ** 2)

    v1, (gn1, gw1) = jax.jit(jax.value_and_grad(loss, argnums=(0, 1)))(nu, state.omega)
    assert np.all(np.asarray(gw1) == 0)  # the initial state is cut off from the end
    # the state at N - K (periodic, no bodies: omega, t and step), from the saves of a plain run
    _, traj = jv.simulate(CFG, state, _params(nu), N, K)
    # values unchanged; the two programs are compiled differently (the gradient's fusions), so in float32
    # they round differently: a few ulps of the sum
    assert float(v1) == pytest.approx(float(jnp.sum(traj.omega[-1] ** 2)), rel=8 * EPS32)
    mid = dataclasses.replace(state, omega=traj.omega[-2], t=traj.t[-2], step=jnp.asarray(N - K, jnp.int32))
    last = jv.make_simulate(CFG, K, K, save_fields=False)
    g_window = jax.jit(jax.grad(lambda nu: jnp.sum(last(mid, _params(nu))[0].omega ** 2)))(nu)
    assert float(g_window) != 0
    np.testing.assert_allclose(float(gn1), float(g_window), rtol=100 * EPS32)


@pytest.mark.slow
def test_wake_gradient_finite_over_hundreds_of_steps():
    """A coarse cylinder wake (D/8, Re 100), 300 steps, nested checkpointing: a finite gradient of the right size.

    Slow (~1.5 min on a loaded 2-core machine, mostly compilation); ``python -m jvortex.app.rollout_study --quick
    --reverse 2000`` checks the same over 2,000 steps against forward mode.
    """
    from jvortex.app.cases import cylinder_wake

    p = cylinder_wake.CASE.params({"resolution": 8, "x0": -2.0, "x1": 6.0, "y0": -2.0, "y1": 2.0, "damping": 8,
                                   "smoothing": 1.0, "t_end": 1.0, "n_saves": 1})
    s = cylinder_wake.setup(p)
    n = 300
    run = jv.make_simulate(s.config, n, save_fields=False, checkpoint="nested")

    def mean_drag(speed):
        prm = dataclasses.replace(s.params, u_inf=jnp.stack([speed, 0 * speed]))
        return jnp.mean(run(s.state, prm)[1].history["force"][-50:, 0, 0])

    v, g = jax.jit(jax.value_and_grad(mean_drag))(jnp.asarray(1.0))
    assert math.isfinite(float(v)) and math.isfinite(float(g))
    assert 0.5 < 2 * float(v) < 3.0  # C_D of the starting wake
    # F ~ C_D U^2 / 2 with C_D nearly constant in U: dF/dU ~ C_D, within a factor of two
    assert 0.5 * (2 * float(v)) < float(g) < 2 * (2 * float(v))
