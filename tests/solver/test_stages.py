"""The step as a composition of named stages: plugging in a stage, swapping one, and checks that fail
when the transport is broken (zeroed or reversed advection)."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jvortex as jv
from jvortex.core.remesh import make_remesher
from jvortex.solver import stages

N = 32
GRID = jv.Grid((N, N), 0.0, 2 * math.pi, "periodic")
X, Y = GRID.mesh()


def make_kolmogorov_forcing(amplitude):
    """A builder of a forcing stage: omega += dt * A sin(y) (Kolmogorov forcing), for Stages(forcing=...)."""

    def build(config, ops):
        f = jnp.asarray(amplitude * np.sin(Y))

        def force(state, params):
            return dataclasses.replace(state, omega=state.omega + params.dt.astype(state.omega.dtype) * f.astype(
                state.omega.dtype))

        return force

    return build


def test_a_plugged_in_forcing_stage_drives_the_exact_forced_flow():
    """With omega(y) only, advection vanishes: d omega/dt = nu omega'' + A sin y has the exact solution
    omega = A sin(y) (1 - exp(-nu t)) / nu from rest. The stage is plugged in through the config; without
    it the field stays zero."""
    A, nu, dt, n = 0.5, 0.05, 0.05, 200
    forced = jv.Config(GRID, stages=jv.Stages(forcing=make_kolmogorov_forcing(A)))
    state = jv.init_state(forced, jnp.zeros(GRID.shape, jnp.float32))
    params = jv.make_params(nu, dt, dtype=jnp.float32)
    final, _ = jv.simulate(forced, state, params, n)
    t = n * dt
    exact = A * np.sin(Y) * (1 - math.exp(-nu * t)) / nu
    err = np.max(np.abs(np.asarray(final.omega) - exact)) / np.max(np.abs(exact))
    # the forcing enters once per step between the half diffusions (a first-order split): O(nu dt) = 2.5e-3
    assert err < 5e-3, err
    plain, _ = jv.simulate(jv.Config(GRID), state, params, n)
    assert float(jnp.max(jnp.abs(plain.omega))) == 0.0


def test_a_swapped_transport_stage_runs_another_remesher():
    """Stages(transport=...) with the scatter remesher gives the run of Config(remesh='scatter')."""

    def scatter_transport(config, ops):
        rm = make_remesher(config.grid, config.kernel, "scatter")
        return stages.make_transport_stage(config, dataclasses.replace(ops, remesher=rm))

    w0 = jnp.asarray(np.sin(X) * np.sin(Y) + 0.3 * np.cos(2 * X + Y), jnp.float32)
    params = jv.make_params(0.01, 0.2, dtype=jnp.float32)
    cheap = dict(scheme="euler", max_shift=1)  # three programs to compile: the cheapest step
    cfg = jv.Config(GRID, stages=jv.Stages(transport=scatter_transport), **cheap)
    ref = jv.Config(GRID, remesh="scatter", **cheap)
    a, _ = jv.simulate(cfg, jv.init_state(cfg, w0), params, 10)
    b, _ = jv.simulate(ref, jv.init_state(ref, w0), params, 10)
    np.testing.assert_allclose(a.omega, b.omega, atol=1e-6)
    plain = jv.Config(GRID, **cheap)
    stencil, _ = jv.simulate(plain, jv.init_state(plain, w0), params, 10)
    assert float(jnp.max(jnp.abs(stencil.omega - b.omega))) > 0  # the swap did change the code path


def test_stages_run_under_their_names():
    """A profile shows the stages: each runs under jax.named_scope of its name."""
    h = 1 / 8
    grid = jv.Grid((48, 32), (-1.5, -2.0), (-1.5 + 48 * h, -2.0 + 32 * h), "unbounded")
    from jvortex.bodies.shapes import Circle

    cfg = jv.Config(grid, damping_width=4)
    body = jv.Body(Circle(jnp.asarray(0.5)), jv.Fixed(jnp.zeros(2)))
    params = jv.make_params(0.01, 0.05, (1.0, 0.0), bodies=(body,))
    state = jv.init_state(cfg, jnp.zeros(grid.shape), bodies=params.bodies)
    text = jax.jit(jv.make_step(cfg)).lower(state, params).as_text(debug_info=True)
    for name in ("body_fields", "velocity", "penalization", "diffusion", "transport", "outflow", "motion"):
        assert f"{name}/" in text or f'"{name}"' in text or f"/{name}" in text, name


def test_unknown_stage_builder_rejected():
    with pytest.raises(ValueError, match="Stages.transport"):
        jv.Stages(transport=3)
    with pytest.raises(ValueError, match="stages="):
        jv.Config(GRID, stages={"transport": None})


# ------------------------------------------------------------------ broken advection must fail
def zeroed_transport(config, ops):
    """A transport stage whose particles do not move (the advection velocity zeroed)."""

    def transport(state, params, spectrum):
        return state

    return transport


def reversed_transport(config, ops):
    """A transport stage with the advection velocity reversed, exactly: transport -omega with -U (the
    induced velocity of -omega is -u, the strengths are linear), then flip the field back."""
    inner = stages.make_transport_stage(config, ops)

    def transport(state, params, spectrum):
        flipped = dataclasses.replace(state, omega=-state.omega)
        out = inner(flipped, dataclasses.replace(params, u_inf=-params.u_inf), None if spectrum is None else -spectrum)
        return dataclasses.replace(out, omega=-out.omega)

    return transport


def translated_taylor_green_error(config):
    """Relative error against the exact Taylor-Green vortex carried by a uniform stream U:
    omega = 2 sin(x - U_x t) sin(y - U_y t) exp(-2 nu t). The vortex is a steady Euler flow, so only the
    free stream moves it: zero or reversed advection leaves it in the wrong place."""
    U, nu, dt, n = (0.7, 0.4), 0.01, 0.1, 20
    w0 = jnp.asarray(2 * np.sin(X) * np.sin(Y), jnp.float32)
    params = jv.make_params(nu, dt, U, dtype=jnp.float32)
    final, _ = jv.simulate(config, jv.init_state(config, w0), params, n)
    t = n * dt
    exact = 2 * np.sin(X - U[0] * t) * np.sin(Y - U[1] * t) * math.exp(-2 * nu * t)
    return float(np.max(np.abs(np.asarray(final.omega) - exact)) / np.max(np.abs(exact)))


#: the translated vortex's tolerance: M4' at 32^2 (h = 0.196) over 20 steps of U dt = 0.08 h-fractions
TRANSLATION_TOL = 2e-2


def test_translated_vortex_is_carried_by_the_free_stream():
    err = translated_taylor_green_error(jv.Config(GRID, kernel="lambda42"))
    assert err < TRANSLATION_TOL, err


@pytest.mark.parametrize("broken", [zeroed_transport, reversed_transport], ids=["zeroed", "reversed"])
def test_translated_vortex_check_fails_with_broken_advection(broken):
    err = translated_taylor_green_error(jv.Config(GRID, kernel="lambda42", stages=jv.Stages(transport=broken)))
    assert err > 10 * TRANSLATION_TOL, err
