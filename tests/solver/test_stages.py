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

SLOW = pytest.mark.slow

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


# -- 3-D: the Taylor-Green vortex at Re 1600 on a grid far too coarse for it -------------------------------------

def _taylor_green_energies(config, dt, steps, every):
    """Kinetic energy / initial of the Taylor-Green vortex (Re 1600) every ``every`` steps, and the final state."""
    g = config.grid
    x, y, z = g.mesh()
    w0 = np.stack([-np.cos(x) * np.sin(y) * np.sin(z), -np.sin(x) * np.cos(y) * np.sin(z),
                   2 * np.sin(x) * np.sin(y) * np.cos(z)]).astype(np.float32)
    velocity = jv.make_velocity_solver(g)
    params = jv.make_params(1 / 1600, dt, ndim=3)
    step = jax.jit(lambda s: jax.lax.fori_loop(0, every, lambda i, s: jv.make_step(config)(s, params), s))
    state = jv.init_state(config, jnp.asarray(w0))
    energy = lambda s: 0.5 * float(jnp.mean(jnp.sum(velocity(s.omega) ** 2, axis=0)))  # noqa: E731
    e0, out = energy(state), []
    for _ in range(steps // every):
        state = step(state)
        out.append(energy(state) / e0)
    return np.asarray(out), state


def test_unresolved_3d_taylor_green_stays_bounded():
    """The Taylor-Green vortex at Re 1600 on 16^3 (dissipation scale far below h): with the stretching cut to the
    2/3 rule's band and the vorticity made solenoidal every step (the defaults) the energy stays below its
    initial value and the run stays finite to t = 8 (measured: to t = 20 at 16^3 and 32^3). Without them the
    same run's energy passes its initial value by t = 3 and the run fails by t = 7 (the step before this fix)."""
    g = jv.Grid((16, 16, 16), 0.0, 2 * math.pi)
    fixed, state = _taylor_green_energies(jv.Config(g, kernel="lambda42"), 0.1, 80, 10)
    assert not bool(state.failed)
    assert np.all(np.isfinite(fixed)) and fixed.max() < 1.0, fixed
    assert 0.6 < fixed[-1] < 0.8, fixed  # it does dissipate (measured 0.70 at t = 8)
    old, state = _taylor_green_energies(jv.Config(g, kernel="lambda42", advection="tensor", dealias=False,
                                                  reproject_every=0), 0.1, 80, 10)
    assert bool(state.failed) or not np.all(np.isfinite(old)) or old.max() > 2.0, old


@pytest.mark.parametrize("every, cases", [(2, ((0, True), (1, False))), pytest.param(1, ((0, True),), marks=SLOW),
                                          pytest.param(0, ((0, False),), marks=SLOW)])
def test_reprojection_removes_a_gradient_vorticity_on_its_steps(every, cases):
    """A pure-gradient vorticity omega = grad(phi) carries no velocity; the step's reprojection (on the steps
    ``reproject_every`` divides: one compiled step called at step 0 and step 1) removes it, and without one it stays
    (nothing moves it). ``reproject_every`` 1 and 0: slow."""
    g = jv.Grid((12, 12, 12), 0.0, 2 * math.pi)
    x, y, z = g.mesh()
    w0 = np.stack([np.cos(x) * np.sin(2 * y), 2 * np.sin(x) * np.cos(2 * y), 0 * z]).astype(np.float32)  # grad(sin x sin 2y)
    config = jv.Config(g, reproject_every=every)
    step_fn = jax.jit(jv.make_step(config))
    for step, removed in cases:
        state = dataclasses.replace(jv.init_state(config, jnp.asarray(w0)), step=jnp.asarray(step, jnp.int32))
        out = step_fn(state, jv.make_params(1e-9, 0.1, ndim=3))
        left = float(jnp.max(jnp.abs(out.omega))) / np.abs(w0).max()
        assert (left < 1e-5) if removed else (left > 0.99), (step, left)


@pytest.mark.parametrize("every, cases, form", [
    (2, ((0, True), (1, False)), "box"), pytest.param(0, ((0, False),), "box", marks=SLOW),
    pytest.param(1, ((0, True),), "spectral", marks=SLOW)])  # test_poisson checks solenoidal_part by default
def test_unbounded_3d_reprojection_removes_a_gradient_vorticity_on_its_steps(every, cases, form):
    """In free space the step makes the vorticity solenoidal on the steps ``reproject_every`` divides: a Gaussian
    gradient field 3 h wide (no velocity) is removed to O(h^2) by the box reprojection (the default,
    :func:`~jvortex.core.reprojection.box_solenoidal`; measured 2.4e-2 of itself at 24^3) and to round-off by the
    spectral one (:meth:`~jvortex.core.poisson.VelocitySolver.solenoidal_part`; 2e-7)."""
    g = jv.Grid((24, 24, 24), -1.0, 1.0, "unbounded")
    x, y, z = g.mesh()
    s = 0.25  # 3 h: its tail at the box edge is exp(-16)
    e = np.exp(-(x**2 + y**2 + z**2) / s**2)
    w0 = np.stack([-2 * x / s**2 * e, -2 * y / s**2 * e, -2 * z / s**2 * e]).astype(np.float32)
    config = jv.Config(g, reproject_every=every, reprojection=form)
    step_fn = jax.jit(jv.make_step(config))
    for step, removed in cases:
        state = dataclasses.replace(jv.init_state(config, jnp.asarray(w0)), step=jnp.asarray(step, jnp.int32))
        out = step_fn(state, jv.make_params(1e-9, 0.01, ndim=3))
        left = float(jnp.max(jnp.abs(out.omega))) / np.abs(w0).max()
        assert (left < (0.05 if form == "box" else 1e-5)) if removed else (left > 0.99), (step, left)
