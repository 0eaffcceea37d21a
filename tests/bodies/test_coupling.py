"""Two-way coupling of free bodies (jvortex.bodies.coupling and the free-body path of the step)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import EPS32

import jvortex as jv
from jvortex.bodies import motions, shapes
from jvortex.bodies.coupling import project, update_velocity
from jvortex.bodies.motions import Body, Fixed, Free


def _free(position, radius=0.5, **kw):
    return Body(shapes.Circle(radius), Free(jnp.asarray(position, float), **kw))


@functools.lru_cache(maxsize=None)
def _step(config):
    """One compiled step per configuration (tests of one configuration share its compilation)."""
    return jax.jit(jv.make_step(config))


def _run(config, omega, params, n):
    state = jv.init_state(config, omega, bodies=params.bodies)
    step = _step(config)
    out = [state]
    for _ in range(n):
        state = step(state, params)
        out.append(state)
    return out


def test_project_recovers_a_rigid_motion():
    grid = jv.Grid((32, 32), (-1, -1), (1, 1), "unbounded")
    x = np.stack(grid.mesh(), axis=-1)
    X = np.array([0.1, -0.05])
    r = x - X
    u = np.stack([0.3 - 0.7 * r[..., 1], -0.2 + 0.7 * r[..., 0]])
    chi = np.exp(-((r**2).sum(-1)) / 0.1)
    V, W = project(jnp.asarray(u), jnp.asarray(chi), jnp.asarray(r), grid.cell_volume)
    # float32: moments of a 32^2 field (pairwise sums, ~log2(1024) ulp) and a 3 x 3 solve: 16 ulp of |u| <= ~1
    np.testing.assert_allclose(V, [0.3, -0.2], atol=16 * EPS32)
    assert float(W) == pytest.approx(0.7, rel=16 * EPS32)


def test_update_velocity_reduces_to_projection_at_equal_density():
    V, W = jnp.array([1.0, 2.0]), 0.3
    v, w = update_velocity(V, W, jnp.array([0.5, 0.0]), -0.1, 1.0, jnp.array([0.0, -9.8]), 0.01)
    np.testing.assert_allclose(v, [0.5, 0.0])
    assert float(w) == pytest.approx(-0.1)
    v, w = update_velocity(V, W, V, W, 2.0, jnp.array([0.0, -9.8]), 0.01)  # no fluid force: (1 - 1/2) g dt
    np.testing.assert_allclose(v, [1.0, 2.0 - 0.049])


def test_neutral_disk_in_a_uniform_stream_moves_with_it():
    grid = jv.Grid((64, 64), (0, 0), (4, 4), "periodic")
    config = jv.Config(grid)
    params = jv.make_params(0.01, 0.02, (1.0, 0.5), bodies=[_free((2.0, 2.0))])
    states = _run(config, np.zeros(grid.shape), params, 20)
    # float32: V is the projection of the uniform stream, to a few ulp; X ~ 2.4 gains dt V twenty times, each sum
    # rounded at half an ulp of 2.4 (measured: V within 1 ulp)
    for s in states[1:]:
        np.testing.assert_allclose(s.poses.velocity[0], [1.0, 0.5], atol=8 * EPS32)
    np.testing.assert_allclose(states[-1].poses.position[0], [2.0 + 0.4, 2.0 + 0.2], atol=20 * 2.4 * EPS32)
    # nothing to correct: no vorticity is made (float32: the slip left is an ulp of |U| = 1, its curl ~ ulp / h)
    assert float(jnp.max(jnp.abs(states[-1].omega))) < 8 * EPS32 / grid.h


def _area_ratio(config, params, i=0):
    """q = |S_w| / |S|: the area of body i's projection weight (its rigid region) over its own area int H."""
    from jvortex.solver.config import make_operators
    from jvortex.solver.stages import mask_offset

    ops = make_operators(config)
    state = jv.init_state(config, np.zeros(config.grid.shape), bodies=params.bodies)
    f = ops.body_fields(tuple(params.bodies), state.poses, state.t, jnp.float32,
                        mask_offset(config, params, jnp.float32))
    ldt = params.lam * params.dt
    weight = ldt * f.chi[i] / (1 + ldt * jnp.sum(f.chi, axis=0))
    H = jv.levelset.heaviside(f.phi[i], config.smoothing * config.grid.h)
    return float(jnp.sum(weight) / jnp.sum(H))


def test_heavy_disk_catches_up_with_the_stream():
    grid = jv.Grid((64, 64), (0, 0), (4, 4), "periodic")
    config = jv.Config(grid)
    params = jv.make_params(0.05, 0.02, (1.0, 0.0), bodies=[_free((2.0, 2.0), density=1.5)])
    states = _run(config, np.zeros(grid.shape), params, 300)
    v = np.array([float(s.poses.velocity[0, 0]) for s in states[1:]])
    # released at rest, it gets mu = q / (rho - 1 + q) of the stream at once, q = |S_w| / |S| the rigid region's
    # area over the body's (2/3 for q = 1; here the nodes inside R = 8h cover q ~ 0.96 of the disc)
    q = _area_ratio(config, params)
    assert 0.9 < q < 1.0, q
    assert v[0] == pytest.approx(q / (1.5 - 1 + q), rel=1e-5)
    assert np.all(np.diff(v) > -1e-6)  # then approaches it monotonically, crossing the periodic edge twice
    assert 1 - v[-1] < 0.5 * (1 - v[20])
    assert bool(jnp.all(jnp.isfinite(states[-1].omega)))


def test_neutral_disk_co_rotates_in_solid_body_rotation():
    grid = jv.Grid((96, 96), (-3, -3), (3, 3), "unbounded")
    x, y = grid.mesh()
    r = np.hypot(x, y)
    omega0 = 1.0  # the patch turns at omega0 / 2
    omega = omega0 * 0.5 * (1 - np.tanh((r - 2.0) / 0.15))
    config = jv.Config(grid)
    params = jv.make_params(1e-3, 0.02, bodies=[_free((0.0, 0.0), radius=0.6)])
    states = _run(config, omega, params, 20)
    w = np.array([float(s.poses.angular_velocity[0]) for s in states[1:]])
    np.testing.assert_allclose(w, 0.5 * omega0, rtol=1e-3)
    assert float(jnp.max(jnp.abs(states[-1].poses.position[0]))) < 1e-6


def _released_acceleration(density, n, sigma=1.0, steps=50):
    """The mean acceleration over the first ``steps`` steps of a disc (R = 0.5, R/h = n/12) released from rest
    off the grid's lattice, in units of the added-mass value (rho - 1) g / (rho + 1), minus 1."""
    grid = jv.Grid((n, n), (-3, -3), (3, 3), "unbounded")
    config = jv.Config(grid, poisson_sigma=sigma)
    g, dt = 1.0, 2e-3
    h = grid.h
    # nu = 1e-6: no viscous drag within the 0.1 s (at 1e-3 the boundary layer's drag is 2 % by then)
    params = jv.make_params(1e-6, dt, bodies=[_free((0.31 * h, 0.17 * h), radius=0.5, density=density)],
                            gravity=(0.0, -g))
    states = _run(config, np.zeros(grid.shape), params, steps)
    v = -float(states[-1].poses.velocity[0, 1])
    return v / (steps * dt) / ((density - 1) * g / (density + 1)) - 1


@pytest.mark.parametrize("density", [1.01, 1.5, 10.0])
def test_released_disk_accelerates_with_its_added_mass(density):
    """A disc released from rest: dV/dt = (rho_s - rho_f) g / (rho_s + rho_f) (added-mass coefficient 1),
    over the first 50 steps, at a density ratio close to 1, at 1.5 and at 10.

    The added mass is that of the rigid region the discrete penalization makes (jvortex.bodies.coupling):
    too large, by first order in h. Measured (float32; the free-body setting poisson_sigma = 1): -6.5 %, -5.3 %,
    -1.3 % at R/h = 8 and -2.6 %, -2.0 %, -0.5 % at R/h = 16 for rho = 1.01, 1.5, 10 (with the default
    smoothing radius 2: -14.9 %, -12.3 %, -3.1 % at R/h = 8). Bounds about 1.3 times those; the error must fall
    at least as fast as h.
    """
    coarse, fine = (_released_acceleration(density, n) for n in (96, 192))
    bound = {1.01: (0.085, 0.035), 1.5: (0.07, 0.027), 10.0: (0.018, 0.007)}[density]
    assert -bound[0] < coarse < 0
    assert -bound[1] < fine < 0
    assert abs(fine) < 0.55 * abs(coarse)


@pytest.mark.slow
def test_smaller_smoothing_radius_lowers_the_added_mass_error():
    """The vortex sheet that the penalization makes is smeared over the velocity solver's smoothing radius,
    and the fluid it drags along adds to the added mass (jvortex.bodies.coupling): radius 2h gives twice the
    error of radius h (measured -14.9 % and -6.5 % at rho = 1.01, R/h = 8)."""
    wide, narrow = (_released_acceleration(1.01, 96, sigma) for sigma in (2.0, 1.0))
    assert wide < 1.8 * narrow < 0


def _momentum_errors(dt, t_end=1.0, n=96):
    """Max over the run of the momentum error relative to sum_i rho_i |S_i| |V_i(0)|, two free discs, periodic box.

    Returns ``(one_fluid, rigid)`` for two bookings of the same state, with
    the body indicators H_i = H_eps(phi_i) (the centred Heaviside, whose
    integral is the body's area |S_i| to O(eps^2)):

    - one fluid: P = int u + sum (rho_i - 1)|S_i| V_i. The scheme's own view:
      the body is a region of the one fluid (u is defined and evolved inside
      it) carrying the extra mass (rho_i - 1)|S_i| at V_i.
    - rigid: P = int (1 - sum H_i) u + sum rho_i |S_i| V_i, the body booked as
      exactly rigid. It differs from the first by sum int H_i (V_i - u): the
      impulse in transit inside the body (of order F dt, handed to V at the next
      projection) plus the sheared fluid in the outer half of H's band.

    The discs start with the flow's rigid projection (no impulsive start).
    """
    from conftest import smooth_periodic_field

    grid = jv.Grid((n, n), (0, 0), (6, 6), "periodic")
    config = jv.Config(grid, mean_flow="momentum")
    omega = jnp.asarray(smooth_periodic_field(grid, np.random.default_rng(3), kmax=2))
    velocity = jv.make_velocity_solver(grid)
    x = jnp.asarray(np.stack(grid.mesh(), axis=-1))
    eps = config.smoothing * grid.h
    u = velocity(omega)
    bodies = []
    for X, R, rho in [((2.0, 3.0), 0.5, 2.0), ((4.2, 2.5), 0.4, 0.8)]:
        r = motions.displacement(x, jnp.asarray(X), grid.length)
        chi = jv.levelset.heaviside(R - jnp.linalg.norm(r, axis=-1) - eps, eps)
        V, W = project(u, chi, r, grid.cell_volume)
        bodies.append(Body(shapes.Circle(R), Free(jnp.asarray(X), velocity=V, angular_velocity=W, density=rho)))
    params = jv.make_params(0.01, dt, bodies=bodies)
    state = jv.enforce_bodies(config, jv.init_state(config, omega, bodies=params.bodies), params)
    step = _step(config)

    def momentum(s):
        u = np.asarray(velocity(s.omega)) + np.asarray(params.u_inf + s.drift)[:, None, None]
        fluid = u.sum(axis=(1, 2)) * grid.cell_volume
        one_fluid, rigid, scale = fluid.copy(), fluid.copy(), 0.0
        for i, b in enumerate(params.bodies):
            phi = motions.level_set(motions.at(b, s.poses, i, s.t), x, s.t, grid.length)
            chi = np.asarray(jv.levelset.heaviside(phi, eps))
            area = chi.sum() * grid.cell_volume
            V = np.asarray(s.poses.velocity[i])
            rho = b.motion.density
            one_fluid += (rho - 1) * area * V
            rigid += rho * area * V - (chi * u).sum(axis=(1, 2)) * grid.cell_volume
            scale += float(rho * area * np.linalg.norm(V))
        return one_fluid, rigid, scale

    p1, p2, scale = momentum(state)
    v0 = np.asarray(state.poses.velocity)
    e1, e2 = [], []
    for _ in range(int(round(t_end / dt))):
        state = step(state, params)
        q1, q2, _ = momentum(state)
        e1.append(np.linalg.norm(q1 - p1) / scale)
        e2.append(np.linalg.norm(q2 - p2) / scale)
    assert np.abs(np.asarray(state.poses.velocity) - v0).max() > 0.1  # momentum did move between bodies and fluid
    return max(e1), max(e2)


def test_momentum_is_conserved_in_a_periodic_box():
    """Gravity off, mean_flow='momentum': fluid plus bodies conserve momentum (see _momentum_errors).

    Booked as one fluid with the bodies' extra mass it is conserved to 2e-5
    (this fails if the drift used another area than the body's mass, e.g. the
    projection weight's node count, which gave 1e-3). Booked with exactly
    rigid bodies it is conserved to 5e-3 at this resolution (96^2, dt = 0.01):
    the slip at the bodies' edge is first order in h (the slow test below
    reaches 1e-3 at 384^2; README).
    """
    one_fluid, rigid = _momentum_errors(0.01)
    assert one_fluid < 1e-4
    assert rigid < 1e-2


@pytest.mark.slow
def test_rigid_momentum_is_first_order_and_reaches_1e_3():
    """Booked with exactly rigid bodies, momentum converges at first order when h and dt are refined together
    (the slip inside the bodies' edge, sum int H_i (V_i - u), is a discretisation error in h, not in dt): measured
    4.8e-3 (96^2, dt = 0.01), 1.9e-3 (192^2, 0.005) and 8.9e-4 (384^2, 0.0025, 400 steps); at a fixed h it does
    not fall with dt alone (96^2: 4.8e-3 / 4.9e-3 / 5.8e-3 at dt = 0.01 / 0.005 / 0.0025). The issue's 1e-3 holds
    from 384^2 at dt = 0.0025."""
    coarse = _momentum_errors(0.005, n=192)[1]
    fine = _momentum_errors(0.0025, n=384)[1]
    assert fine < 1e-3
    assert fine < 0.6 * coarse


@pytest.mark.x64
@pytest.mark.slow  # 20 s; test_gradients.py::test_free_body_directional_derivative runs by default
@pytest.mark.parametrize("free_body_setting", [False, True])
def test_gradient_of_settling_distance_wrt_density(free_body_setting):
    """d(distance fallen)/d(density) against central differences, with the defaults and with the free-body cases'
    setting (smoothing radius h, the masks moved out by the splitting slip)."""
    grid = jv.Grid((48, 48), (-3, -3), (3, 3), "unbounded")
    config = jv.Config(grid, poisson_sigma=1.0, splitting_correction=True) if free_body_setting else jv.Config(grid)
    n = 8

    def distance(rho):
        params = jv.make_params(0.05, 0.01, bodies=[_free((0.0, 0.0), radius=0.6, density=rho)], gravity=(0.0, -1.0))
        state = jv.init_state(config, jnp.zeros(grid.shape), bodies=params.bodies)
        state, _ = jv.make_simulate(config, n)(state, params)
        return -state.poses.position[0, 1]

    # one compiled program gives the gradient and the values for the differences (compilation dominates)
    f = jax.jit(jax.value_and_grad(distance))
    rho = 1.5
    g = float(f(rho)[1])
    e = 1e-5
    fd = (float(f(rho + e)[0]) - float(f(rho - e)[0])) / (2 * e)
    assert g > 0
    assert g == pytest.approx(fd, rel=1e-5)


@pytest.mark.slow  # test_gradient_of_settling_distance_wrt_density differentiates a free body by default
@pytest.mark.x64
def test_gradient_through_the_splitting_correction_wrt_viscosity():
    """The mask's support moves with sqrt(nu dt) (jvortex.bodies.fields.splitting_slip): d(distance fallen)/d(nu)
    of a settling disc against central differences."""
    grid = jv.Grid((48, 48), (-3, -3), (3, 3), "unbounded")
    config = jv.Config(grid, poisson_sigma=1.0, splitting_correction=True)

    def distance(nu):
        params = jv.make_params(nu, 0.01, bodies=[_free((0.0, 0.0), radius=0.6, density=1.5)], gravity=(0.0, -1.0))
        state = jv.init_state(config, jnp.zeros(grid.shape), bodies=params.bodies)
        state, _ = jv.make_simulate(config, 8)(state, params)
        return -state.poses.position[0, 1]

    f = jax.jit(jax.value_and_grad(distance))
    nu = 0.05
    g = float(f(nu)[1])
    e = 1e-6
    fd = (float(f(nu + e)[0]) - float(f(nu - e)[0])) / (2 * e)
    assert g < 0  # more viscous, more drag: it falls less far
    assert g == pytest.approx(fd, rel=1e-4)


@pytest.mark.slow  # the same program as test_gradient_through_a_collision, which runs by default
@pytest.mark.x64
def test_gradient_of_the_minimum_gap_wrt_the_initial_offset():
    """d(minimum gap of two colliding discs over the run)/d(initial position of one), against central differences
    (the kiss proxy of the issue: the gap's minimum over the steps, taken at its step)."""
    def min_gap(x0):
        hist, _ = _head_on(x0, n_steps=40, n=64)
        X = hist["position"]
        return jnp.min(jnp.linalg.norm(X[:, 0] - X[:, 1], axis=-1) - 0.8)

    f = jax.jit(jax.value_and_grad(min_gap))
    x0 = 3.3
    value, g = map(float, f(x0))
    assert 0 < value < 0.2  # they come into contact range
    e = 1e-6
    fd = (float(f(x0 + e)[0]) - float(f(x0 - e)[0])) / (2 * e)
    assert np.isfinite(g)
    assert g == pytest.approx(fd, rel=1e-4)


def test_free_body_errors():
    grid = jv.Grid((64, 64), (0, 0), (4, 4), "unbounded")
    config = jv.Config(grid)
    with pytest.raises(ValueError, match="density"):
        jv.make_params(0.01, 0.01, bodies=[_free((2.0, 2.0), density=0.0)])
    with pytest.raises(ValueError, match="overlap"):
        jv.init_state(config, np.zeros(grid.shape), bodies=[_free((2.0, 2.0)), _free((2.6, 2.0))])
    with pytest.raises(ValueError, match="free body reaches the edge"):
        jv.init_state(config, np.zeros(grid.shape), bodies=[_free((0.6, 2.0))])
    with pytest.raises(ValueError, match="grid points across"):
        jv.init_state(config, np.zeros(grid.shape), bodies=[_free((2.0, 2.0), radius=0.15)])
    with pytest.raises(ValueError, match="centroid"):
        off = Body(shapes.Transformed(shapes.Circle(0.5), offset=(0.2, 0.0)), Free(jnp.array([2.0, 2.0])))
        jv.init_state(config, np.zeros(grid.shape), bodies=[off])
    with pytest.raises(ValueError, match="collision_range"):
        jv.Config(grid, collision_range=0.5)
    with pytest.raises(ValueError, match="mean_flow"):
        jv.Config(grid, mean_flow="momentum")
    two = jv.Config(grid, penalization_iterations=2)
    params = jv.make_params(0.01, 0.01, bodies=[_free((2.0, 2.0))])
    state = jv.init_state(two, np.zeros(grid.shape), bodies=params.bodies)
    with pytest.raises(ValueError, match="penalization_iterations"):
        jv.make_step(two)(state, params)


def test_walls_and_mixed_bodies_run_together():
    """A fixed container, a prescribed body and a free one in one simulation."""
    grid = jv.Grid((96, 96), (-0.5, -0.5), (4.5, 4.5), "unbounded")
    config = jv.Config(grid)
    box = shapes.Difference(shapes.Box((2.0, 2.0)), shapes.Box((1.5, 1.5)))
    bodies = [Body(box, Fixed(jnp.array([2.0, 2.0]))),
              Body(shapes.Circle(0.35), jv.Rotating(jnp.array([1.0, 1.0]), 2.0)),
              _free((2.5, 2.5), radius=0.35, density=1.2)]
    params = jv.make_params(0.02, 0.01, bodies=bodies, gravity=(0.0, -1.0))
    states = _run(config, np.zeros(grid.shape), params, 10)
    s = states[-1]
    assert bool(jnp.all(jnp.isfinite(s.omega)))
    assert float(s.poses.velocity[2, 1]) < 0  # the free disc falls
    np.testing.assert_allclose(s.poses.position[:2], [[2.0, 2.0], [1.0, 1.0]])
    assert float(s.poses.orientation[1]) == pytest.approx(0.2, rel=1e-6)


def _head_on(x_left, n_steps=60, n=96):
    """Two equal free discs thrown at each other in a periodic box (fluid moving with them at first)."""
    grid = jv.Grid((n, n // 2), (0, 0), (6, 3), "periodic")
    config = jv.Config(grid)
    bodies = [_free((x_left, 1.5), radius=0.4, density=2.0, velocity=jnp.array([1.0, 0.0])),
              _free((4.5, 1.5), radius=0.4, density=2.0, velocity=jnp.array([-1.0, 0.0]))]
    params = jv.make_params(0.01, 0.01, bodies=bodies)
    state = jv.enforce_bodies(config, jv.init_state(config, jnp.zeros(grid.shape), bodies=params.bodies), params)
    state, traj = jv.make_simulate(config, n_steps)(state, params)
    return traj.history, grid


def test_free_discs_collide_without_overlap_and_rebound():
    hist = jax.jit(lambda x: _head_on(x, n_steps=80)[0])(3.0)
    grid = jv.Grid((96, 48), (0, 0), (6, 3), "periodic")
    X = np.asarray(hist["position"])
    V = np.asarray(hist["velocity"])
    gap = np.linalg.norm(X[:, 0] - X[:, 1], axis=-1) - 0.8
    assert gap.min() >= 0  # never overlap
    assert gap.min() < 4 * jv.Config(grid).collision_range * grid.h  # they did come into range
    assert V[-1, 0, 0] < 0 < V[-1, 1, 0]  # and bounced back
    np.testing.assert_allclose(V[-1, 0], -V[-1, 1], atol=1e-5)  # symmetrically


def test_disc_rests_on_the_floor_of_a_container():
    p = {"t_end": 0.12, "resolution": 16}
    from jvortex.app.cases import settling_disk

    params = settling_disk.CASE.params(dict(p, y0=0.4))
    s = settling_disk.setup(params)
    state, traj = jv.simulate(s.config, s.state, s.params, s.n_steps, s.save_every, save_fields=False)
    y = np.asarray(traj.history["position"])[:, 1, 1]
    assert np.all(y - 0.125 > 0)  # the disc's bottom stays above the floor
    assert y[-1] < 0.4 - 0.1  # after falling onto it


@pytest.mark.x64
@pytest.mark.slow  # 30 s; the collisions' forward tests and the free-body gradients run by default
def test_gradient_through_a_collision():
    """d(final position of disc 0)/d(its initial position) across a rebound, against central differences.

    The map is smooth but steep (the projection weight turns from 0 to 1 within
    a few thousandths of h at the body's edge), so the differences need a small
    step: at 1e-6 they agree with the gradient to 4e-7 (1e-4: 4e-3; 1e-3: 30 %).
    """
    def final_x(x0):
        hist, _ = _head_on(x0, n_steps=40, n=64)
        return hist["position"][-1, 0, 0]

    f = jax.jit(jax.value_and_grad(final_x))  # one program for the gradient and the differences
    x0 = 3.3
    value, g = map(float, f(x0))
    assert value < x0 + 0.15  # it came back: the collision is inside the window
    e = 1e-6
    fd = (float(f(x0 + e)[0]) - float(f(x0 - e)[0])) / (2 * e)
    assert np.isfinite(g)
    assert g == pytest.approx(fd, rel=1e-5)


def test_light_disc_rises_and_stays_finite():
    """rho_s / rho_f = 0.5: the recursion stays stable (error factor (1 - 1/rho)/2 = -1/2) and the disc rises."""
    grid = jv.Grid((96, 96), (-3, -3), (3, 3), "unbounded")
    params = jv.make_params(1e-2, 2e-3, bodies=[_free((0.0, -1.0), radius=0.5, density=0.5)], gravity=(0.0, -1.0))
    states = _run(jv.Config(grid), np.zeros(grid.shape), params, 60)
    v = np.array([float(s.poses.velocity[0, 1]) for s in states[1:]])
    assert np.all(np.isfinite(v)) and np.all(v[5:] > 0)
    a = (v[-1] - v[-11]) / (10 * 2e-3)
    assert 0.2 < a < 1 / 3 * 1.05  # the added-mass value 1/3 g, less the growing drag
