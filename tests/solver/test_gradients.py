"""Derivatives of whole simulations (50 steps) against central finite differences, in float64.

Every differentiable input a user may optimise is checked: the shape
parameters (circle radius, ellipse semi-axes and orientation, Fourier-star
coefficients, NACA thickness), the penalization parameter lambda, the
viscosity, the free stream, the amplitude and frequency of an oscillating
body, the density of a free body and gravity, and the initial vorticity. Each
check is a directional derivative: ``jax.jvp`` of the simulation along a
direction ``d`` in parameter space against the central difference
``(f(p + e d) - f(p - e d)) / 2e`` of the same simulation, for a vector ``f``
of smooth objectives (per-body mean forces over the last 10 steps and the
final enstrophy; for the free body its final pose and velocity). The error is
the max-norm of the difference relative to the max-norm of the derivative and
must be below ``RTOL = 1e-4``; the measured errors are 5e-11 to 8e-9.

Cost: compiling dominates (a scene's simulation and its jvp take ~5-15 s of
CPU to compile, one direction ~0.5 s to evaluate), so two scenes serve all
the directions: prescribed bodies in a periodic box, and a free body in an
unbounded one. Reverse mode (``jax.grad``) is the transpose of the same
linearisation; it is exercised over 6-40 steps in test_penalization,
test_coupling and test_collisions and not repeated here, where one compile of
it would cost 15-25 s of CPU.

Choosing the difference step ``e``. The central difference has a truncation
error ``e**2 |f'''| / 6`` and a round-off error ``~ u |f| / e`` (``u ~ 1e-16``
times the mild growth of round-off over 50 steps). The maps are smooth but only
C^1 in places: the smoothed Heaviside of the mask has a jump of its second
derivative at ``phi = +-eps``, and a sampled polygon's distance has kinks on
its medial axis (deep inside, where the mask is saturated); such a jump within
``e`` of a node adds an error ``O(e)`` instead of ``O(e**2)``, one more reason
to keep ``e`` small. Measured on these scenes, with ``e`` relative to the
parameter: ``1e-5`` gives 1e-10..2e-5 (truncation: the Fourier coefficients
are the worst), ``1e-6`` 5e-11..8e-9, ``1e-7`` 1e-9..4e-8 (round-off); hence
``e = 1e-6`` relative unless a comment says otherwise.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import smooth_periodic_field

# central differences with steps of 1e-6..1e-7 against a tolerance of 1e-4: float64 only (see above)
pytestmark = pytest.mark.x64

import jvortex as jv
from jvortex.bodies.shapes import NACA, Circle, Ellipse, FourierStar, Transformed

N_STEPS = 50
RTOL = 1e-4


def _relative_error(tangent, fd):
    tangent, fd = np.asarray(tangent), np.asarray(fd)
    return float(np.max(np.abs(tangent - fd)) / np.max(np.abs(fd)))


def _shifted(theta, d, s):
    return jax.tree_util.tree_map(lambda a, b: a + s * b, theta, d)


def _check_direction(scene, name):
    """The jvp along the scene's direction ``name`` against the central difference; returns the relative error."""
    f, jvp, theta, directions, steps = scene
    d, e = directions[name], steps[name]
    _, tangent = jvp(theta, d)
    fd = (f(_shifted(theta, d, e)) - f(_shifted(theta, d, -e))) / (2 * e)
    tangent, fd = np.asarray(tangent), np.asarray(fd)
    assert np.all(np.isfinite(tangent)), f"{name}: non-finite derivative {tangent}"
    # a derivative that is not negligible, so that the check can fail (the smallest here, lam's, is 2e-2)
    assert np.max(np.abs(fd)) > 1e-3, f"{name}: the objectives barely depend on it ({fd})"
    return _relative_error(tangent, fd)


def _unit(theta, name, vec=None):
    """A direction along the parameter ``name`` (``vec``: its components; default all ones)."""
    d = jax.tree_util.tree_map(jnp.zeros_like, theta)
    d[name] = jnp.ones_like(theta[name]) if vec is None else jnp.asarray(vec, theta[name].dtype)
    return d


# --------------------------------------------------------------------------------------------------------------------
# Scene A: three prescribed bodies in a periodic box, 48 x 48 (h = 1/16), every body >= 8 nodes across: a rotated
# ellipse oscillating in both directions, a Fourier star and a thick NACA section at an angle of attack, in a free
# stream with some initial vorticity. lambda dt = 10, so that the forces depend on lambda at all (with the default
# lambda dt ~ 1e6 its derivative is ~1e-6 of the others). Through jv.make_simulate. Objectives: each body's mean
# force over the last 10 steps and the final enstrophy.
# --------------------------------------------------------------------------------------------------------------------

GRID_A = jv.Grid((48, 48), (0.0, 0.0), (3.0, 3.0), "periodic")
DT_A = 0.4 * GRID_A.h


def _bodies_a(p):
    ellipse = Transformed(Ellipse(p["ell_a"], p["ell_b"]), jnp.zeros(2), p["ell_angle"])
    return (
        jv.Body(ellipse, jv.Oscillating(jnp.array([0.8, 0.8]), p["amplitude"], p["frequency"], 0.3)),
        jv.Body(FourierStar(jnp.asarray(0.38), p["star_a"], p["star_b"], n_samples=256),
                jv.Fixed(jnp.array([2.2, 0.8]))),
        jv.Body(NACA(p["naca_t"], chord=2.0, n_samples=200), jv.Fixed(jnp.array([0.5, 2.2]), -0.1)),
    )


@pytest.fixture(scope="module")
def scene_a():
    rng = np.random.default_rng(7)
    config = jv.Config(GRID_A)
    theta = dict(
        amplitude=jnp.array([0.05, 0.08]), frequency=jnp.asarray(0.8),
        ell_a=jnp.asarray(0.45), ell_b=jnp.asarray(0.30), ell_angle=jnp.asarray(0.3),
        star_a=jnp.array([0.05, 0.08, 0.03]), star_b=jnp.array([0.02, 0.0, 0.06]),
        naca_t=jnp.asarray(0.3),
        lam=jnp.asarray(10.0 / DT_A), nu=jnp.asarray(0.01), u_inf=jnp.array([1.0, 0.15]),
        omega0=jnp.asarray(smooth_periodic_field(GRID_A, rng, kmax=2, scale=0.3)),
    )
    jv.init_state(config, theta["omega0"], bodies=_bodies_a(theta))  # the bodies fit the grid (checked when concrete)
    run = jv.make_simulate(config, N_STEPS, N_STEPS, save_fields=False)

    def f(p):
        bodies = _bodies_a(p)
        params = jv.Params(p["nu"], jnp.asarray(DT_A), p["u_inf"], p["lam"], bodies, jnp.zeros(2))
        _, traj = run(jv.init_state(config, p["omega0"], bodies=bodies), params)
        force = jnp.mean(traj.history["force"][-10:], axis=0).ravel()  # (3 bodies x 2,)
        return jnp.concatenate([force, traj.diagnostics["enstrophy"][-1:]])

    w = smooth_periodic_field(GRID_A, np.random.default_rng(99), kmax=3)
    directions = {
        "oscillation amplitude": _unit(theta, "amplitude", rng.standard_normal(2)),
        "oscillation frequency": _unit(theta, "frequency"),
        "ellipse a": _unit(theta, "ell_a"),
        "ellipse b": _unit(theta, "ell_b"),
        "ellipse angle": _unit(theta, "ell_angle"),
        "fourier coefficients": {**_unit(theta, "star_a", rng.standard_normal(3)),
                                 "star_b": jnp.asarray(rng.standard_normal(3))},
        "naca thickness": _unit(theta, "naca_t"),
        "lam": _unit(theta, "lam"),
        "nu": _unit(theta, "nu"),
        "u_inf": _unit(theta, "u_inf", rng.standard_normal(2)),
        "initial vorticity": _unit(theta, "omega0", w / np.abs(w).max()),
    }
    # e = 1e-6 relative to the parameter (lengths, rates and coefficients are O(0.1..1) here, angles O(1)
    # radians): see the module docstring. lam and nu: 1e-6 of their values. The initial vorticity enters the
    # objectives almost linearly (the enstrophy quadratically), so the truncation error is negligible at any step,
    # and a larger one, 1e-4 of the direction's max (|omega0| ~ 1), avoids round-off (1e-6 gives 7e-8, 1e-4 2e-10).
    steps = {k: 1e-6 for k in directions}
    steps.update({"lam": 1e-6 * float(theta["lam"]), "nu": 1e-6 * float(theta["nu"]), "initial vorticity": 1e-4})
    return jax.jit(f), jax.jit(lambda p, d: jax.jvp(f, (p,), (d,))), theta, directions, steps


SCENE_A = [pytest.param("oscillation amplitude", marks=pytest.mark.slow),  # "oscillation frequency" runs by default
           "oscillation frequency", "ellipse a", pytest.param("ellipse b", marks=pytest.mark.slow), pytest.param("ellipse angle", marks=pytest.mark.slow), "fourier coefficients", pytest.param("naca thickness", marks=pytest.mark.slow),
           pytest.param("lam", marks=pytest.mark.slow), "nu", pytest.param("u_inf", marks=pytest.mark.slow),
           "initial vorticity"]  # slow ones: the same path as a default sibling (a body's shape, a scalar parameter)


@pytest.mark.parametrize("name", SCENE_A)
def test_prescribed_bodies_directional_derivative(scene_a, name):
    err = _check_direction(scene_a, name)
    print(f"{name}: relative error {err:.2e}")
    assert err < RTOL


# --------------------------------------------------------------------------------------------------------------------
# Scene B: a free disc (density 1.5) falling under gravity in an unbounded box, 40 x 40 (h = 1/16), released with
# a sideways velocity next to a vortex blob, which also turns it a little; default lambda = 1e8. Through a lax.scan of
# jv.make_step. Objectives: the final position, velocity, angle and angular velocity.
# --------------------------------------------------------------------------------------------------------------------

GRID_B = jv.Grid((40, 40), (-1.25, -1.25), (1.25, 1.25), "unbounded")
DT_B = 0.01


def _body_b(radius, density):
    return jv.Body(Circle(radius), jv.Free(jnp.array([-0.1, 0.1]), jnp.array([0.2, 0.0]), angle=0.3, density=density))


@pytest.fixture(scope="module")
def scene_b():
    config = jv.Config(GRID_B)
    X, Y = GRID_B.mesh()
    omega = jnp.asarray(2.0 * np.exp(-((X - 0.55) ** 2 + (Y + 0.1) ** 2) / 0.04))
    theta = dict(radius=jnp.asarray(0.3), density=jnp.asarray(1.5), gravity=jnp.array([0.0, -1.0]))
    # the state does not depend on the radius or the density (only the initial pose and velocity)
    state0 = jv.init_state(config, omega, bodies=(_body_b(theta["radius"], theta["density"]),))
    step = jv.make_step(config)

    def f(p):
        params = jv.make_params(0.01, DT_B, bodies=(_body_b(p["radius"], p["density"]),), gravity=p["gravity"])
        state, _ = jax.lax.scan(lambda s, _: (step(s, params), None), state0, None, length=N_STEPS)
        k = state.poses
        return jnp.concatenate([k.position[0], k.velocity[0], k.angle, k.angular_velocity])

    directions = {"circle radius": _unit(theta, "radius"), "density": _unit(theta, "density"),
                  "gravity": _unit(theta, "gravity", [0.6, -0.8])}
    # density 1.5 and |g| = 1: e = 1e-6 (see the module docstring). The radius needs a smaller step: with
    # lambda dt = 1e6 the free body's projection weight lambda dt chi / (1 + lambda dt chi) turns from 0.1 to 0.9
    # where chi = 1e-7..1e-5, in the mask's tail (chi ~ pi^2 x^3 / 12 at phi = eps x), a band only ~0.05 h wide at
    # the body's surface, so the objectives curve sharply as the surface moves. Measured errors: e = 3e-6
    # (1e-5 relative) 3e-5, 3e-7 3e-7, 3e-8 5e-9 (still far above round-off).
    steps = {"circle radius": 1e-7 * float(theta["radius"]), "density": 1e-6, "gravity": 1e-6}
    return jax.jit(f), jax.jit(lambda p, d: jax.jvp(f, (p,), (d,))), theta, directions, steps


@pytest.mark.parametrize("name", ["circle radius", "density", "gravity"])
def test_free_body_directional_derivative(scene_b, name):
    err = _check_direction(scene_b, name)
    print(f"{name}: relative error {err:.2e}")
    assert err < RTOL
