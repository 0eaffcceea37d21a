r"""Shape optimisation through the solver: a fixed-area star-shaped body and a drag objective.

The parameterisation
--------------------
:class:`FixedAreaStar` maps an unconstrained vector :math:`z` to the
:class:`jvortex.bodies.shapes.FourierStar`

.. math:: r(\theta) = r_0\Big(1 + \sum_{k=1}^K a_k\cos k\theta + b_k\sin k\theta\Big)

with two guarantees that hold for **every** :math:`z` (so any optimiser step
is admissible):

* **Fixed area.** The area of the smooth curve is
  :math:`\pi r_0^2(1 + \tfrac12\sum_k(a_k^2 + b_k^2))`, so
  :math:`r_0 = R/\sqrt{1 + \tfrac12\sum_k(a_k^2 + b_k^2)}` gives exactly the
  area :math:`\pi R^2` of the circle of radius :math:`R`.
* **Positive radius, simple boundary.** With :math:`z_k = (z^a_k, z^b_k)` the
  mode-:math:`k` pair and :math:`S = \sum_k\sqrt{|z_k|^2 + \delta^2}` (a
  smoothed mixed :math:`\ell_1/\ell_2` norm, :math:`\delta` =
  ``smoothing``), the coefficients are
  :math:`(a_k, b_k) = \rho\,\tanh(S)/S\;z_k`. Since
  :math:`|a_k\cos k\theta + b_k\sin k\theta| \le |(a_k, b_k)|` and
  :math:`\sum_k|(a_k, b_k)| \le \rho\tanh S < \rho`,

  .. math:: r(\theta)/r_0 \ge 1 - \sum_k|(a_k, b_k)| > 1 - \rho > 0 .

  A star-shaped curve with :math:`r > 0` is a simple closed curve (and the
  polygon through its samples at increasing angles is a simple polygon), so
  no step can make the body self-intersect. Near the circle the map is
  :math:`c \approx \rho z`.

``symmetric=True`` keeps only the cosine modes: bodies symmetric about the
x-axis (the steady Re = 40 wake is symmetric, and the drag is even in the
sine coefficients there, so their gradient vanishes at symmetric shapes).

What the parameterisation cannot guarantee is that the body stays resolved
by a given grid (at least ``jvortex.solver.MIN_POINTS_ACROSS`` points across
its thickness); :func:`check_resolved` tests a concrete shape and raises
:class:`ShapeError` naming the iteration and the coefficients.

The objective
-------------
:func:`make_drag_objective` returns the pure
:math:`J(z) = \overline{C_D} = \frac{1}{N_a}\sum_{n > N - N_a} F_x^n/(\tfrac12\rho U^2 D)`,
the mean momentum-exchange drag (:mod:`jvortex.bodies.penalization`) over the last
:math:`N_a` steps of an impulsive start of :math:`N` steps, with
:math:`D = 2R` the diameter of the circle of the same area. Its gradient is
the reverse-mode (discrete adjoint) derivative through every step of the
solver (``jax.value_and_grad``); ``make_simulate(..., checkpoint=True)``
stores one state per save and recomputes the steps in between, so memory
grows with the number of saves rather than the number of steps.

**Penalization and smoothness.** With the validated :math:`\lambda = 10^8`
(:math:`\lambda\Delta t \sim 10^7`) the rigid region is the set of nodes
where the mask :math:`\chi = H_\varepsilon(\phi - s\varepsilon)` is nonzero at
all; the drag is then a nearly piecewise-constant function of the shape
(measured at D/h = 10: flat for one sign of a mode, a kink at the circle) and
its gradient is useless. With :math:`\lambda\Delta t` of order 10
(``drag_problem(..., lam_dt=10)``) the body is slightly porous across the
smooth edge of the mask and the drag is smooth: the adjoint derivative
matched central differences to 1-2 % in the example's runs. Optima found this
way are to be verified with the rigid body (the example does so).

References: O. Pironneau, *On optimum design in fluid mechanics*, J. Fluid
Mech. 64 (1974) 97-110 (minimum-drag bodies at fixed area in Stokes and
Navier-Stokes flow); R. Glowinski and O. Pironneau, *On the numerical
computation of the minimum-drag profile in laminar flow*, J. Fluid Mech. 72
(1975) 385-389.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from jvortex import solver
from jvortex.bodies.motions import Body, Fixed
from jvortex.bodies.shapes import Circle, FourierStar
from jvortex.core.grid import Grid

__all__ = ["FixedAreaStar", "ShapeError", "DragProblem", "drag_problem", "max_amplitude_for", "make_drag_function",
           "make_drag_objective", "check_resolved", "make_optimizer", "optimise", "directional_check",
           "OPTIMIZERS"]


class ShapeError(ValueError):
    """A shape the optimisation cannot continue with (named iteration and coefficients)."""


def _is_concrete(x) -> bool:
    return not any(isinstance(v, jax.core.Tracer) for v in jax.tree_util.tree_leaves(x))


@dataclasses.dataclass(frozen=True)
class FixedAreaStar:
    r"""Unconstrained vector :math:`z` -> a :class:`~jvortex.bodies.shapes.FourierStar` of area :math:`\pi R^2` with :math:`r > 0`.

    Attributes:
      radius: :math:`R`, the radius of the circle whose area is kept (> 0).
      n_modes: :math:`K`, the Fourier modes 1..K (>= 1).
      symmetric: cosine modes only (``n_params = K``), else cosine and sine
        (``n_params = 2K``, ``z = [z^a_1..z^a_K, z^b_1..z^b_K]``).
      max_amplitude: :math:`\rho` in (0, 1): :math:`r(\theta) > (1 - \rho) r_0`.
      n_samples: boundary samples of the FourierStar polygon (>= 8).
      smoothing: :math:`\delta > 0` of the smoothed norm :math:`S` (keeps the map smooth at :math:`z = 0`).

    ``z = 0`` is the circle. See the module docstring for the equations.
    """

    radius: float = 0.5
    n_modes: int = 4
    symmetric: bool = True
    max_amplitude: float = 0.6
    n_samples: int = 256
    smoothing: float = 1e-3

    def __post_init__(self):
        r = self.radius
        if isinstance(r, bool) or not isinstance(r, (int, float, np.floating, np.integer)) or not (
                math.isfinite(r) and r > 0):
            raise ValueError(f"radius={r!r}: must be a finite number > 0")
        k = self.n_modes
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"n_modes={k!r}: must be an integer >= 1")
        if not isinstance(self.symmetric, bool):
            raise ValueError(f"symmetric={self.symmetric!r}: must be True or False")
        rho = self.max_amplitude
        if isinstance(rho, bool) or not isinstance(rho, (int, float, np.floating)) or not (0 < rho < 1):
            raise ValueError(f"max_amplitude={rho!r}: must be in (0, 1) (r(theta) > (1 - max_amplitude) r0 > 0)")
        n = self.n_samples
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 8:
            raise ValueError(f"n_samples={n!r}: must be an integer >= 8")
        d = self.smoothing
        if isinstance(d, bool) or not isinstance(d, (int, float, np.floating)) or not (math.isfinite(d) and d > 0):
            raise ValueError(f"smoothing={d!r}: must be a finite number > 0")

    @property
    def n_params(self) -> int:
        return self.n_modes if self.symmetric else 2 * self.n_modes

    def zeros(self, dtype=None):
        """The circle: ``z = 0``."""
        return jnp.zeros(self.n_params, dtype or jnp.result_type(float))

    def _check(self, z):
        z = jnp.asarray(z)
        if z.shape != (self.n_params,):
            raise ValueError(f"z: shape {z.shape} is not ({self.n_params},) (n_modes={self.n_modes}, "
                             f"symmetric={self.symmetric})")
        if not jnp.issubdtype(z.dtype, jnp.floating):
            z = z.astype(jnp.result_type(float))
        if _is_concrete(z) and not bool(jnp.all(jnp.isfinite(z))):
            raise ValueError(f"z={np.asarray(z).tolist()}: must be finite")
        return z

    def coefficients(self, z):
        r"""``(a, b)``, each ``(K,)``: :math:`(a_k, b_k) = \rho\tanh(S)/S\,z_k`, :math:`\sum_k|(a_k, b_k)| < \rho`."""
        z = self._check(z)
        K = self.n_modes
        za = z[:K]
        zb = jnp.zeros_like(za) if self.symmetric else z[K:]
        S = jnp.sum(jnp.sqrt(za**2 + zb**2 + self.smoothing**2))  # >= K delta > 0: no singularity
        f = self.max_amplitude * jnp.tanh(S) / S
        return f * za, f * zb

    def mean_radius(self, a, b):
        r""":math:`r_0 = R/\sqrt{1 + \tfrac12\sum_k(a_k^2 + b_k^2)}` (area :math:`\pi R^2`)."""
        return self.radius / jnp.sqrt(1.0 + 0.5 * jnp.sum(a**2 + b**2))

    def shape(self, z) -> FourierStar:
        """The :class:`~jvortex.bodies.shapes.FourierStar` of ``z`` (area ``pi radius**2``, ``r > 0``)."""
        a, b = self.coefficients(z)
        return FourierStar(self.mean_radius(a, b), a, b, n_samples=self.n_samples)

    def radius_bound(self, z):
        r"""The guaranteed lower bound of :math:`r(\theta)/r_0`: :math:`1 - \sum_k|(a_k, b_k)|` (> 1 - rho)."""
        a, b = self.coefficients(z)
        return 1.0 - jnp.sum(jnp.sqrt(a**2 + b**2))

    def describe(self, z) -> str:
        """The coefficients of ``z`` as text (for logs and error messages)."""
        a, b = (np.asarray(c, dtype=float) for c in self.coefficients(z))
        r0 = float(self.mean_radius(jnp.asarray(a), jnp.asarray(b)))
        parts = [f"r0={r0:.5f}"] + [f"a{k + 1}={v:+.5f}" for k, v in enumerate(a)]
        if not self.symmetric:
            parts += [f"b{k + 1}={v:+.5f}" for k, v in enumerate(b)]
        return ", ".join(parts)


@dataclasses.dataclass(frozen=True)
class DragProblem:
    """A body held fixed at the origin of an unbounded box in a uniform stream ``U = (u_inf, 0)``.

    ``config`` is static; ``nu``, ``dt``, ``lam`` and ``u_inf`` go into the
    :class:`~jvortex.solver.Params`; the objective averages the drag over the
    last ``n_average`` of ``n_steps`` steps (``save_every`` steps per saved,
    checkpointed segment). ``start_sheet``: begin from the impulsive start's
    vortex sheet (:func:`jvortex.solver.enforce_bodies`, ``sheet_iterations``
    updates), else from rest (the first step's penalization makes the sheet).
    ``kick``: circulation of a small vortex behind the body at t = 0 that
    breaks the symmetry (shedding flows; 0 for none), as in
    :mod:`jvortex.app.cases.cylinder_wake`.
    """

    config: solver.Config
    re: float
    nu: float
    dt: float
    u_inf: float
    lam: float
    n_steps: int
    save_every: int
    n_average: int
    diameter: float
    start_sheet: bool = True
    sheet_iterations: int = 20
    kick: float = 0.0

    @property
    def t_end(self) -> float:
        return self.n_steps * self.dt

    @property
    def resolution(self) -> float:
        return self.diameter / self.config.grid.h

    def omega0(self):
        grid = self.config.grid
        omega = np.zeros(grid.shape)
        if self.kick:
            X, Y = grid.mesh()
            core = 0.25 * self.diameter
            omega += self.kick / (np.pi * core**2) * np.exp(-((X - 1.25 * self.diameter) ** 2
                                                              + (Y - 0.5 * self.diameter) ** 2) / core**2)
        return jnp.asarray(omega, jnp.result_type(float))

    def params(self, shape):
        body = Body(shape, Fixed(jnp.zeros(2)))
        return solver.make_params(self.nu, self.dt, (self.u_inf, 0.0), bodies=(body,), lam=self.lam)

    def describe(self) -> str:
        g = self.config.grid
        return (f"Re {self.re:g}, D/h = {self.resolution:g}, grid {g.shape[0]} x {g.shape[1]} on "
                f"[{g.lower[0]:.3g}, {g.upper[0]:.3g}] x [{g.lower[1]:.3g}, {g.upper[1]:.3g}], dt = {self.dt:.4g}, "
                f"{self.n_steps} steps to t = {self.t_end:.4g}, mean over the last {self.n_average * self.dt:.4g}, "
                f"lambda dt = {self.lam * self.dt:.3g}, {self.config.penalization_iterations} penalization "
                f"update(s), outflow band {self.config.damping_width} cells")


def _positive(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not (
            math.isfinite(v) and v > 0):
        raise ValueError(f"{name}={v!r}: must be a finite number > 0")


def drag_problem(re: float, resolution: float, box=(-2.0, 6.0, -2.0, 2.0), t_end: float = 12.0,
                 average: float = 4.0, cfl: float = 1.0, damping: int = 16, iterations: int = 2,
                 n_saves: int = 16, diameter: float = 1.0, smoothing: float = 1.5, mask_shift: float = 1.0,
                 kernel: str = "m4p", max_shift: int = 2, lam: float | None = None, lam_dt: float | None = None,
                 start_sheet: bool = True, kick: float = 0.0) -> DragProblem:
    r"""The flow setup of the cylinder cases (:mod:`jvortex.app.cases.cylinder`) for a body of diameter ``diameter``.

    ``U = 1``, :math:`\nu = UD/Re`; ``resolution`` = D/h; ``box`` =
    ``(x0, x1, y0, y1)`` in diameters (the rows of nodes are placed
    symmetrically about y = 0, none on it); an outflow band of ``damping``
    cells; :math:`\Delta t = \min(c\,h/U,\ 0.9h^2/(2\nu),\ 0.9(M - \tfrac12)h/U)`
    (``cfl`` = c, ``max_shift`` = M), rounded so that ``n_saves`` segments
    reach ``t_end``; the objective averages the last ``average`` time units.

    The penalization parameter is ``lam``, or ``lam_dt / dt`` (give at most
    one; default :data:`jvortex.solver.DEFAULT_LAMBDA`, the validated rigid
    body). With :math:`\lambda\Delta t \gg 1` the rigid region is the set of
    nodes where the mask is nonzero at all, so the drag is a nearly piecewise
    constant function of the shape and its gradient is useless; a moderate
    :math:`\lambda\Delta t` (about 10) makes the body slightly porous over the
    mask's smooth edge and the drag a smooth function of the shape (see the
    example ``examples/shape_optimisation.py``).
    """
    for name, v in (("re", re), ("resolution", resolution), ("t_end", t_end), ("average", average), ("cfl", cfl),
                    ("diameter", diameter)):
        _positive(name, v)
    if average > t_end:
        raise ValueError(f"average={average!r}: must be <= t_end={t_end!r}")
    try:
        box = tuple(float(v) for v in box)
    except (TypeError, ValueError):
        raise ValueError(f"box={box!r}: expected four numbers (x0, x1, y0, y1) in diameters") from None
    if len(box) != 4 or not (box[0] < -1 and box[1] > 1 and box[2] < -1 and box[3] > 1):
        raise ValueError(f"box={box!r}: expected (x0, x1, y0, y1) in diameters with x0, y0 < -1 and x1, y1 > 1 "
                         "(the body reaches up to one diameter from its centre)")
    if lam is not None and lam_dt is not None:
        raise ValueError(f"lam={lam!r}, lam_dt={lam_dt!r}: give at most one of them")
    if lam is not None:
        _positive("lam", lam)
    if lam_dt is not None:
        _positive("lam_dt", lam_dt)
    D = float(diameter)
    h = D / resolution
    x0, x1, y0, y1 = (v * D for v in box)
    nx, ny = int(round((x1 - x0) / h)), int(round((y1 - y0) / h))
    # rows symmetric about y = 0 and none on it (ny even, nodes at +-(j + 1/2) h): a symmetric body gets a
    # symmetric mask, and no row of nodes passes through the polygon's vertices at theta = 0 and pi
    ny += ny % 2
    y0 = -(ny - 1) / 2 * h
    grid = Grid((nx, ny), (x0, y0), (x0 + nx * h, y0 + ny * h), "unbounded")
    config = solver.Config(grid, kernel=kernel, max_shift=max_shift, smoothing=smoothing, mask_shift=mask_shift,
                           penalization_iterations=iterations, damping_width=damping)
    nu = D / re
    dt_max = min(cfl * h, 0.9 * h**2 / (2 * nu), 0.9 * (max_shift - 0.5) * h)
    n = max(1, math.ceil(t_end / dt_max - 1e-9))
    save_every = max(1, math.ceil(n / n_saves))
    n = save_every * math.ceil(n / save_every)
    dt = t_end / n
    n_average = max(1, int(round(average / dt)))
    if lam_dt is not None:
        lam = lam_dt / dt
    elif lam is None:
        lam = solver.DEFAULT_LAMBDA
    return DragProblem(config, float(re), nu, dt, 1.0, float(lam), n, save_every, n_average, D, start_sheet,
                       kick=float(kick))


def max_amplitude_for(problem: DragProblem, radius: float | None = None, margin: float = 0.0) -> float:
    r"""The largest ``max_amplitude`` :math:`\rho` for which every shape stays resolved on ``problem``'s grid.

    The inscribed radius of a star-shaped body about the origin is at least
    :math:`\min_\theta r \ge (1 - \rho) r_0 \ge (1 - \rho) R/\sqrt{1 + \rho^2/2}`,
    and some node lies within :math:`h/\sqrt2` of the origin, so
    :math:`2\max\phi/h \ge` ``MIN_POINTS_ACROSS`` holds when
    :math:`(1 - \rho)R/\sqrt{1 + \rho^2/2} \ge (\tfrac12 N_{\min} + 1/\sqrt2 + m)h`
    (``margin`` = m cells). Raises ``ValueError`` when even the circle is not resolved.
    """
    R = problem.diameter / 2 if radius is None else float(radius)
    h = problem.config.grid.h
    need = (solver.MIN_POINTS_ACROSS / 2 + 1 / math.sqrt(2) + margin) * h
    g = lambda rho: (1 - rho) * R / math.sqrt(1 + rho**2 / 2) - need  # noqa: E731 (decreasing in rho)
    if g(0.0) <= 0:
        raise ValueError(f"resolution={problem.resolution:g}: the circle of radius {R:g} has fewer than "
                         f"{solver.MIN_POINTS_ACROSS} + margin points across; refine the grid")
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if g(mid) > 0 else (lo, mid)
    return lo


def make_drag_function(problem: DragProblem, checkpoint: bool = True):
    r"""The pure ``drag(shape) -> (mean C_D, aux)`` of a 2-D shape held fixed at the origin.

    :math:`C_D = F_x/(\tfrac12\rho U^2 D)` per step from the momentum exchange
    (``traj.history["force"]``), averaged over the last ``problem.n_average``
    steps. ``aux``: ``"cd"`` and ``"cl"`` of every step (``(n_steps,)``, the
    force of step n at its start time :math:`t^n`), ``"omega"`` (the final
    vorticity) and ``"overflow"`` (the run's stencil-overflow flag). The
    initial state is built once with a circle of diameter ``problem.diameter``
    (a fixed body's kinematics do not depend on its shape) and checked against
    the grid; the shape itself is not checked here (see :func:`check_resolved`).
    """
    if not isinstance(problem, DragProblem):
        raise ValueError(f"problem={problem!r}: expected a DragProblem (see drag_problem)")
    config = problem.config
    circle = problem.params(Circle(jnp.asarray(problem.diameter / 2)))
    state0 = solver.init_state(config, problem.omega0(), bodies=circle.bodies)
    run = solver.make_simulate(config, problem.n_steps, problem.save_every, save_fields=False, checkpoint=checkpoint)
    scale = 1.0 / (0.5 * problem.u_inf**2 * problem.diameter)
    n_avg = problem.n_average

    def drag(shape):
        params = problem.params(shape)
        state = state0
        if problem.start_sheet:  # one update per loop step: a small graph to compile (and to differentiate)
            state = jax.lax.fori_loop(0, problem.sheet_iterations,
                                      lambda _, s: solver.enforce_bodies(config, s, params, iterations=1), state)
        final, traj = run(state, params)
        f = traj.history["force"][:, 0] * scale
        cd = jnp.mean(f[-n_avg:, 0])
        return cd, {"cd": f[:, 0], "cl": f[:, 1], "omega": final.omega, "overflow": final.overflow}

    return drag


def make_drag_objective(problem: DragProblem, param: FixedAreaStar, checkpoint: bool = True):
    r"""The pure ``objective(z) -> (mean C_D, aux)``: :func:`make_drag_function` of ``param.shape(z)``.

    For ``jax.value_and_grad(objective, has_aux=True)``: the gradient is the
    reverse-mode derivative through every step (the discrete adjoint).
    """
    if not isinstance(param, FixedAreaStar):
        raise ValueError(f"param={param!r}: expected a FixedAreaStar")
    if not isinstance(problem, DragProblem):
        raise ValueError(f"problem={problem!r}: expected a DragProblem (see drag_problem)")
    if abs(2 * param.radius - problem.diameter) > 1e-12 * problem.diameter:
        raise ValueError(f"param.radius={param.radius!r}: must be half the problem's diameter {problem.diameter!r} "
                         "(the drag coefficient is based on the diameter of the circle of the same area)")
    drag = make_drag_function(problem, checkpoint)
    return lambda z: drag(param.shape(z))


def check_resolved(problem: DragProblem, param: FixedAreaStar, z, iteration: int | None = None) -> float:
    """Raise :class:`ShapeError` if the shape of ``z`` does not fit or is not resolved by the grid.

    Runs :func:`jvortex.check_bodies` (the body inside the box, away from its
    edge, and at least ``MIN_POINTS_ACROSS`` grid points across) and checks that
    the level set marks no node beyond the body's largest radius as inside.
    The message names the iteration and the coefficients. Returns the grid
    points across the body (``2 max(phi) / h``).
    """
    shape = param.shape(z)
    where = "" if iteration is None else f"iteration {iteration}: "
    what = f"{where}the shape {param.describe(z)} (z={np.asarray(z).round(5).tolist()})"
    try:
        solver.check_bodies(problem.config, problem.params(shape).bodies)
    except ValueError as e:
        raise ShapeError(f"{what} cannot be simulated on this grid: {e}. Stop: refine the grid (resolution), lower "
                         f"max_amplitude={param.max_amplitude} (see max_amplitude_for), or take smaller "
                         "steps") from None
    grid = problem.config.grid
    x = np.stack(grid.mesh(), axis=-1)
    phi = np.asarray(shape(jnp.asarray(x)))
    th = np.linspace(0.0, 2 * np.pi, 4 * param.n_samples, endpoint=False)
    a, b = (np.asarray(c, dtype=float) for c in (shape.a, shape.b))
    k = np.arange(1, a.size + 1)
    r_max = float(shape.r0) * float(np.max(1 + a @ np.cos(np.outer(k, th)) + b @ np.sin(np.outer(k, th))))
    wrong = (phi > 0) & (np.hypot(x[..., 0], x[..., 1]) > r_max + grid.h)
    if np.any(wrong):
        i = np.argwhere(wrong)[0]
        raise ShapeError(f"{what}: the level set marks {int(wrong.sum())} grid nodes outside the body as inside "
                         f"(first at x = {x[tuple(i)].tolist()}, beyond r_max = {r_max:.4g}); the polygon's "
                         "inside test failed on this grid")
    return 2.0 * float(phi.max()) / grid.h


OPTIMIZERS = ("adam", "lbfgs")


def make_optimizer(name: str, learning_rate: float = 0.05, linesearch_steps: int = 6):
    """``optax.adam(learning_rate)`` or ``optax.lbfgs`` with a zoom line search of at most ``linesearch_steps``."""
    import optax

    if name == "adam":
        _positive("learning_rate", learning_rate)
        return optax.adam(learning_rate)
    if name == "lbfgs":
        return optax.lbfgs(memory_size=8,
                           linesearch=optax.scale_by_zoom_linesearch(max_linesearch_steps=int(linesearch_steps)))
    raise ValueError(f"optimizer={name!r}: allowed values are {OPTIMIZERS}")


def directional_check(value_and_grad, z, eps: float = 0.02) -> dict:
    r"""The adjoint directional derivative along the unit gradient :math:`d = g/|g|` against a central difference.

    ``value_and_grad(z) -> ((value, aux), grad)`` (e.g. the jitted
    ``jax.value_and_grad(objective, has_aux=True)``). Returns ``{"ad": g.d,
    "fd": (J(z + eps d) - J(z - eps d)) / (2 eps), "rel": |ad - fd|/|fd|, "eps"}``.
    """
    _positive("eps", eps)
    (_, _), g = value_and_grad(z)
    n = float(jnp.linalg.norm(g))
    if not (n > 0 and math.isfinite(n)):
        raise FloatingPointError(f"directional_check: the gradient norm is {n} at z={np.asarray(z).tolist()}")
    d = g / n
    (jp, _), _ = value_and_grad(z + eps * d)
    (jm, _), _ = value_and_grad(z - eps * d)
    fd = (float(jp) - float(jm)) / (2 * eps)
    ad = float(jnp.dot(g, d))
    return {"ad": ad, "fd": fd, "rel": abs(ad - fd) / abs(fd) if fd else math.inf, "eps": eps}


def optimise(objective, z0, optimizer, n_iterations: int, check=None, callback=None, value_and_grad=None):
    r"""Minimise ``objective(z) -> (value, aux)`` from ``z0`` with the optax ``optimizer``.

    Each iteration evaluates the value and gradient (``value_and_grad``,
    default ``jax.jit(jax.value_and_grad(objective, has_aux=True))``), calls ``check(i, z)`` (e.g. :func:`check_resolved`; it may
    raise to stop) and ``callback(record)``, then takes one optimiser step;
    L-BFGS (``optax.lbfgs``) also evaluates the objective in its line search.
    After ``n_iterations`` steps the final iterate is evaluated too. Returns
    the list of records ``{"iteration", "z", "value", "grad", "grad_norm",
    "aux", "wall"}`` (``n_iterations + 1`` of them; with a line search also
    ``"linesearch_steps"``, the objective evaluations it took).
    """
    import time

    import optax

    n_iterations = int(n_iterations)
    if n_iterations < 0:
        raise ValueError(f"n_iterations={n_iterations!r}: must be >= 0")
    vg = jax.jit(jax.value_and_grad(objective, has_aux=True)) if value_and_grad is None else value_and_grad
    value_fn = lambda z: objective(z)[0]  # noqa: E731
    extra = isinstance(optimizer, optax.GradientTransformationExtraArgs)  # (those ignore what they do not use)

    @jax.jit
    def update(z, state, value, grad):
        kw = {"value": value, "grad": grad, "value_fn": value_fn} if extra else {}
        updates, state = optimizer.update(grad, state, z, **kw)
        return optax.apply_updates(z, updates), state

    z = jnp.asarray(z0)
    state = optimizer.init(z)
    records = []
    for i in range(n_iterations + 1):
        t0 = time.perf_counter()
        if check is not None:
            check(i, z)
        (value, aux), grad = vg(z)
        value = float(value)
        if not math.isfinite(value) or not bool(jnp.all(jnp.isfinite(grad))):
            raise FloatingPointError(f"iteration {i}: the objective {value} or its gradient "
                                     f"{np.asarray(grad).tolist()} is not finite at z={np.asarray(z).tolist()}")
        rec = {"iteration": i, "z": np.asarray(z), "value": value, "grad": np.asarray(grad),
               "grad_norm": float(jnp.linalg.norm(grad)), "aux": jax.tree_util.tree_map(np.asarray, aux)}
        if i < n_iterations:
            z, state = update(z, state, value, grad)
            info = optax.tree_utils.tree_get(state, "info", None)  # L-BFGS: the zoom line search's record
            if info is not None and hasattr(info, "num_linesearch_steps"):
                rec["linesearch_steps"] = int(info.num_linesearch_steps)
        rec["wall"] = time.perf_counter() - t0
        records.append(rec)
        if callback is not None:
            callback(rec)
    return records
