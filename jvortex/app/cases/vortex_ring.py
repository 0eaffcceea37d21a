r"""A thin Gaussian vortex ring in free space against Saffman's formula for its speed.

The ring (radius :math:`R = 1`, circulation :math:`\Gamma = 1`, axis :math:`z`) starts with the Gaussian core

.. math:: \omega_\theta = \frac{\Gamma}{\pi\sigma_0^2}\,e^{-s^2/\sigma_0^2},\qquad s^2 = (r - R)^2 + z^2,

and :math:`\mathrm{Re}_\Gamma = \Gamma/\nu = 1000`. To first order in :math:`\sigma/R` it moves at (Saffman 1970;
the Fraenkel-Saffman formula with the Gaussian core's constant)

.. math:: U = \frac{\Gamma}{4\pi R}\Big[\ln\frac{8R}{\sigma} - C\Big],\qquad
          C = \tfrac12(1 - \gamma + \ln 2) = 0.5580,\qquad \sigma^2 = \sigma_0^2 + 4\nu t,

(:math:`\gamma` Euler's constant; :math:`C` follows from the kinetic energy of the core's swirl,
:math:`v = \Gamma(1 - e^{-s^2/\sigma^2})/(2\pi s)`). The next order, from the core's elliptic strain (Fukumoto &
Moffatt 2000), lowers :math:`U` by about 0.2 % at :math:`\sigma/R = 0.1` and 1.2 % at 0.2.

Ours: the ring's position and radius by Saffman's impulse-weighted definitions,
:math:`Z = \int z\,\omega_\theta r^2\,dA/\int\omega_\theta r^2\,dA` and
:math:`R^2 = \int\omega_\theta r^2\,dA/\int\omega_\theta\,dA` over the meridian plane (node sums with
:math:`dV = 2\pi r\,dA`), :math:`U = dZ/dt` by central differences of the saves, against the formula with the
measured :math:`R(t)` and :math:`\sigma(t)`, averaged over the second half of the run (the Gaussian first relaxes
into the strained core of a moving ring). The free-space solver runs with ``poisson_sigma = 1``: its default
smoothing radius 2h widens a core 2-3 h wide and slows the ring by 5 % (a/h = 2) and 1.7 % (a/h = 3).
"""

from __future__ import annotations

import math
import os
import time

import jax.numpy as jnp
import numpy as np
from scipy.special import erfc

from jvortex import solver
from jvortex.app.cases.base import Case, Check, Setup, Validation, steps_for, x64
from jvortex.app.plotting import figure, isosurface, save
from jvortex.core.diagnostics import impulse
from jvortex.core.grid import Grid

CITATION = ("P. G. Saffman (1970), Stud. Appl. Math. 49, 371-380 (ring speed); L. E. Fraenkel (1972), J. Fluid Mech. "
            "51, 119-135; Y. Fukumoto & H. K. Moffatt (2000), J. Fluid Mech. 417, 1-45 (higher order); Stanaway, "
            "Cantwell & Spalart (1988), NASA TM 101041 (numerical rings against Saffman)")

SAFFMAN_C = 0.5 * (1 - 0.5772156649015329 + math.log(2))  # 0.5580
GAMMA, RADIUS = 1.0, 1.0
DEFAULTS = {"core": 0.1, "h_per_core": 3.0, "re": 1000.0, "t_end": 1.5, "cfl": 0.4, "save_dt": 0.1, "kernel": "m4p",
            "advection": "auto", "poisson_sigma": 1.0}
FULL = {}
QUICK = {"core": 0.2, "h_per_core": 2.0, "t_end": 2.0}
TOL = 0.02  # the 2 % at a/R = 0.1; the quick a/R = 0.2 ring is held to 3 % (measured -0.9 %)
QUICK_TOL = 0.03


def ring_vorticity(grid: Grid, core: float, solenoidal: bool = False) -> np.ndarray:
    r"""The Gaussian ring's vorticity :math:`\omega_\theta e_\theta` (module docstring) on the nodes of ``grid``.

    ``solenoidal``: instead, the central-difference curl :math:`D\times(B e_z)` of its compact vector potential
    :math:`B = \frac{\Gamma}{\sqrt\pi\,\sigma_0}e^{-z^2/\sigma_0^2}\,\tfrac12\mathrm{erfc}\frac{r - R}{\sigma_0}`
    (:math:`-\partial_r B = \omega_\theta`: a disc of thickness :math:`\sim\sigma_0` spanning the ring), zero beyond
    the box: the same ring to :math:`O(h^2)`, whose central divergence is zero on every lattice node, as the
    conservative step (``Config(conservative=True)``) keeps it."""
    x, y, z = grid.mesh()
    r = np.maximum(np.hypot(x, y), 1e-12)
    if solenoidal:
        B = GAMMA / (math.sqrt(math.pi) * core) * np.exp(-(z**2) / core**2) * 0.5 * erfc((r - RADIUS) / core)
        Bp = np.pad(B, 1)
        dx = (Bp[2:, 1:-1, 1:-1] - Bp[:-2, 1:-1, 1:-1]) / (2 * grid.spacing[0])
        dy = (Bp[1:-1, 2:, 1:-1] - Bp[1:-1, :-2, 1:-1]) / (2 * grid.spacing[1])
        return np.stack([dy, -dx, 0 * B])
    w = GAMMA / (math.pi * core**2) * np.exp(-((r - RADIUS) ** 2 + z**2) / core**2)
    return np.stack([-y / r * w, x / r * w, 0 * w])


def saffman_speed(R, sigma) -> np.ndarray:
    r""":math:`U = \Gamma/(4\pi R)\,[\ln(8R/\sigma) - 0.5580]` (module docstring)."""
    R, sigma = np.asarray(R), np.asarray(sigma)
    return GAMMA / (4 * math.pi * R) * (np.log(8 * R / sigma) - SAFFMAN_C)


def ring_position(grid: Grid, omega) -> tuple[float, float]:
    r"""Saffman's ``(Z, R)`` of a ring about the :math:`z` axis from its vorticity (module docstring)."""
    x, y, z = grid.mesh()
    w = np.asarray(omega, np.float64)
    r = np.maximum(np.hypot(x, y), 1e-12)
    wt = (x * w[1] - y * w[0]) / r
    return float(np.sum(z * wt * r) / np.sum(wt * r)), float(np.sqrt(np.sum(wt * r) / np.sum(wt / r)))


def grid_for(core: float, h_per_core: float, t_end: float, axial: float = 0.0) -> Grid:
    """An unbounded box holding the ring with a margin of 4 cores + 0.2 (+ ``axial`` at both ends of the axis) and its
    travel (0.3 per unit time)."""
    h = core / h_per_core
    m = 4 * core + 0.2
    lo = (-(RADIUS + m), -(RADIUS + m), -m - axial)
    up = (RADIUS + m, RADIUS + m, m + axial + 0.3 * t_end)
    n = tuple(int(math.ceil((u - low) / h)) for low, u in zip(lo, up))
    return Grid(n, lo, tuple(low + k * h for low, k in zip(lo, n)), "unbounded")


def setup(p) -> Setup:
    r"""The ring with core ``core`` on :func:`grid_for`'s box, step from the Lagrangian CFL ``cfl`` against the
    peak vorticity, saved every ``save_dt``."""
    grid = grid_for(p["core"], p["h_per_core"], p["t_end"])
    config = solver.Config(grid, kernel=p["kernel"], advection=p["advection"], poisson_sigma=p["poisson_sigma"])
    omega = jnp.asarray(ring_vorticity(grid, p["core"]), jnp.float32)
    dt_max = min(p["cfl"] * math.pi * p["core"] ** 2 / GAMMA, p["save_dt"])
    n_steps, save_every, dt = steps_for(p["t_end"], dt_max, n_saves=int(round(p["t_end"] / p["save_dt"])))
    return Setup(config, solver.init_state(config, omega), solver.make_params(GAMMA / p["re"], dt, ndim=3), n_steps,
                 save_every)


def speed_history(s: Setup, core: float):
    r"""Run ``s``; return ``(t, Z, R, U, U_saffman, final)`` at the saves (from the start)."""
    final, traj = solver.simulate(s.config, s.state, s.params, s.n_steps, s.save_every)
    grid = s.config.grid
    t = np.concatenate([[0.0], np.asarray(traj.t)])
    ZR = np.asarray([ring_position(grid, s.state.omega)] + [ring_position(grid, w) for w in traj.omega])
    U = np.gradient(ZR[:, 0], t)
    sigma = np.sqrt(core**2 + 4 * float(s.params.nu) * t)
    return t, ZR[:, 0], ZR[:, 1], U, saffman_speed(ZR[:, 1], sigma), final


#: the isosurface drawn: |omega| at this fraction of its largest value
ISO_LEVEL = 0.1


def draw_isosurface(grid: Grid, omega, t: float, path: str) -> str:
    r"""Write a picture of the isosurface :math:`|\omega| = 0.1\max|\omega|` (:data:`ISO_LEVEL`) of the ring
    ``omega`` at time ``t``, coloured by height :math:`z` (at Re 1000 and t <= 2 no wake reaches even 2 % of the
    peak: the surface is the core's torus)."""
    w = np.asarray(omega, np.float64)
    mag = np.sqrt(np.sum(w**2, axis=0))
    nx, ny, nz = grid.shape
    return isosurface(path, grid, w, ISO_LEVEL * float(mag.max()), "z", view=(28.0, -60.0), label="z",
                      title=f"vortex ring, |ω| = {ISO_LEVEL:g} max|ω| at t = {t:g} ({nx} x {ny} x {nz})",
                      figsize=(6.0, 4.6))


#: the conservation run (the issue's check): a/R, a/h, step, steps; tolerances on the node sum of omega over
#: max|omega| x the box's volume and on the impulse's relative change. The conservative step keeps the node sum to
#: round-off at any step and the impulse to its time error, which falls as dt^2-dt^4 per unit time (at t = 1:
#: 7.0e-7 / 7.5e-8 / 4.5e-9 / 5.5e-10 for dt = 0.02 / 0.01 / 0.005 / 0.0025); dt = 0.005 is a Lagrangian CFL of 0.015.
#: At dt = 0.01 (CFL 0.03) the 500 steps end at 1.5e-6, above the tolerance (README "3-D", "Conservation").
CONSERVATION = {"core": 0.2, "h_per_core": 2.0, "dt": 0.005, "n_steps": 500}
CONSERVATION_TOL = {"total_vorticity": 1e-10, "impulse_change": 1e-6}


#: the steps :func:`conservation_history` runs: the conservative one and the default's two reprojections
CONSERVATION_MODES = ("conservative", "box", "spectral")


def conservation_history(mode: str = "conservative", every: int = 50, **kw) -> dict:
    r"""The inviscid ring in float64 (:data:`CONSERVATION`, overridden by ``kw``; :math:`\nu = 10^{-12}`,
    ``poisson_sigma = 1``): ``mode="conservative"``, the conservative step (``Config(conservative=True)``) from the
    lattice-solenoidal ring (:func:`ring_vorticity` with ``solenoidal=True``); ``"box"`` or ``"spectral"``, the
    default step with ``Config(reprojection=mode)`` from the sampled Gaussian ring. Every ``every`` steps: the node
    sum of :math:`\omega` over :math:`\max|\omega|` times the box's volume (largest component), the impulse's
    change relative to its start, the largest :math:`|\omega|` on the box's faces and the peak, both over the
    initial peak. Runs under ``x64(True)``."""
    if mode not in CONSERVATION_MODES:
        raise ValueError(f"mode={mode!r}: allowed values are {CONSERVATION_MODES}")
    p = dict(CONSERVATION, **kw)
    with x64(True):
        grid = grid_for(p["core"], p["h_per_core"], p["n_steps"] * p["dt"], axial=0.2)
        conservative = mode == "conservative"
        config = solver.Config(grid, poisson_sigma=1.0, conservative=conservative,
                               reprojection=None if conservative else mode)
        omega = jnp.asarray(ring_vorticity(grid, p["core"], solenoidal=conservative), jnp.float64)
        t0 = time.perf_counter()
        _, traj = solver.simulate(config, solver.init_state(config, omega), solver.make_params(1e-12, p["dt"], ndim=3),
                                  p["n_steps"], every, on_failure="flag")
        fields = np.asarray(traj.omega)
        wall = time.perf_counter() - t0
        peak, volume = float(jnp.abs(omega).max()), math.prod(grid.length)
        I0 = np.asarray(impulse(grid, omega))
        rows = []
        for k, w in enumerate(fields):
            rows.append({"step": (k + 1) * every,
                         "total_vorticity": float(np.abs(w.sum(axis=(1, 2, 3))).max() * grid.cell_volume / (peak * volume)),
                         "impulse_change": float(np.abs(np.asarray(impulse(grid, jnp.asarray(w))) - I0).max()
                                                 / np.abs(I0).max()),
                         "faces": float(max(np.abs(np.take(w, [0, -1], axis=a)).max() for a in (1, 2, 3)) / peak),
                         "peak": float(np.abs(w).max() / peak)})
    return {"mode": mode, "grid": list(grid.shape), "wall_s": wall, **p, "rows": rows}


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    r"""The ring at :math:`\sigma_0/R = 0.1` (h = a/3, to t = 1.5; ``quick``: 0.2, h = a/2, to t = 2): the mean of
    :math:`U/U_\text{Saffman} - 1` over the second half within 2 % (quick: 3 %); the full run also checks
    :func:`conservation_history` of the conservative step against :data:`CONSERVATION_TOL` (the issue's 1e-10 and
    1e-6; measured 1.9e-17 and 2.1e-7, README "3-D"). Draws ``<outdir>/vortex-ring.png``
    and ``vortex-ring-isosurface.png`` (:func:`draw_isosurface`)."""
    p = CASE.params(QUICK if quick else FULL)
    s = setup(p)
    t, Z, R, U, Us, final = speed_history(s, p["core"])
    late = t >= 0.5 * t[-1]
    dev = float(np.mean(U[late] / Us[late] - 1))
    tol = QUICK_TOL if quick else TOL
    shape = s.config.grid.shape
    checks = [Check(f"a/R = {p['core']:g}, a/h = {p['h_per_core']:g} ({shape[0]} x {shape[1]} x {shape[2]}): mean "
                    f"U/U_Saffman - 1 over {0.5 * t[-1]:g} <= t <= {t[-1]:g}", dev, 0.0, f"within {tol:.0%}",
                    abs(dev) <= tol and not bool(final.failed))]
    row = {"core": p["core"], "h_per_core": p["h_per_core"], "shape": list(shape), "dt": float(s.params.dt),
           "steps": int(s.n_steps), "mean_speed_dev": dev, "U_end": float(U[-1]), "U_saffman_end": float(Us[-1]),
           "R_drift": float(R[-1] / R[0] - 1)}
    fig, axes = figure(1, 2, figsize=(11, 4.2))
    axes[0].plot(t, Us, "k-", lw=1.0, label="Saffman (1970), first order")
    axes[0].plot(t, U, "C0o-", ms=3, label=f"jvortex, a/R = {p['core']:g}, a/h = {p['h_per_core']:g}")
    axes[0].set(xlabel="t", ylabel="ring speed dZ/dt", title="Gaussian vortex ring, Re_Γ = 1000")
    axes[0].legend(fontsize=8)
    grid = s.config.grid
    x, y, z = grid.mesh()
    w = np.asarray(final.omega, np.float64)
    j = grid.shape[1] // 2
    axes[1].contourf(x[:, j, :], z[:, j, :], np.linalg.norm(w, axis=0)[:, j, :], levels=20, cmap="viridis")
    axes[1].set(xlabel="x", ylabel="z", title=f"|ω| in the plane y = {y[0, j, 0]:.2f} at t = {t[-1]:g}", aspect="equal")
    fig_path = save(fig, os.path.join(outdir, "vortex-ring.png"))
    draw_isosurface(grid, w, float(t[-1]), os.path.join(outdir, "vortex-ring-isosurface.png"))
    table = [row]
    if not quick:  # the conservation check: float64, inviscid, 500 steps
        cons = conservation_history()
        worst = {k: max(r[k] for r in cons["rows"]) for k in CONSERVATION_TOL}
        for k, tol in CONSERVATION_TOL.items():
            checks.append(Check(f"conservative step, inviscid float64 ring, a/R {cons['core']:g}, a/h {cons['h_per_core']:g}, "
                                f"{cons['n_steps']} steps of {cons['dt']:g}: largest {k.replace('_', ' ')}",
                                worst[k], 0.0, f"<= {tol:g}", worst[k] <= tol))
        table.append({"conservation": cons})
    return Validation("vortex-ring", CITATION, checks, fig_path, table)


CASE = Case(
    name="vortex-ring",
    description="3-D Gaussian vortex ring in free space against Saffman's speed formula",
    defaults=DEFAULTS,
    setup=setup,
    validate=validate,
)
