r"""Stokes flow through a square array of discs: drag against Hasimoto (1959) and Sangani & Acrivos (1982).

Setup: the periodic unit cell :math:`[-L/2, L/2]^2` with one disc of radius
:math:`a = L\sqrt{\phi/\pi}` at its centre (solid fraction :math:`\phi`), :math:`\nu = \mu = 1`
(:math:`\rho_f = 1`).

* **Fixed** disc: the box-mean velocity is held at :math:`U\hat x` (``Config(mean_flow="fixed")``, the
  default), which is the superficial velocity of the flow through the array (the velocity inside the
  disc is zero); the force that holds the mean is a uniform pressure gradient :math:`G`, and in the
  steady state the penalization force on the disc is :math:`F = GL^2`, the force of Sangani & Acrivos.
* **Free** disc of density ratio :math:`\rho_s/\rho_f` under gravity :math:`g`: the same array seen
  from the particles (a sedimenting square array at zero volume flux). At its terminal velocity
  :math:`U_t` the fluid's force on it is its weight less buoyancy, :math:`(\rho_s/\rho_f - 1)\pi a^2 g`,
  so :math:`U_t = (\rho_s/\rho_f - 1)\pi a^2 g/(\mu K)`.

Reference (:data:`SANGANI_ACRIVOS`): :math:`K = F/(\mu U)` of Sangani & Acrivos (1982, Int. J.
Multiphase Flow 8, 193-206), table 1, 15.56, 24.83, 51.53 at :math:`\phi` = 0.05, 0.1, 0.2 (the values
quoted with that table by the Basilisk test ``src/test/cylinders.c``); at :math:`\phi = 0.01` their
dilute series :math:`K = 4\pi/(-\tfrac12\ln\phi - 0.738 + \phi - 0.887\phi^2 + 2.039\phi^3)`
(Hasimoto's leading terms; it gives 15.55 and 24.81 at 0.05 and 0.1, within 0.1 % of the table).
Tolerance 2 % (the issue). The table also gives the effective radius the drag implies
(:func:`effective_radius`): where the no-slip surface sits.

Low Reynolds number: :math:`Re = 2aU/\nu = 2a \cdot 10^{-2}`. The time step is
:math:`\nu\Delta t/h^2 =` ``c_dt``; the run lasts ``t_end`` (the slowest viscous mode of the unit cell,
:math:`e^{-4\pi^2\nu t}`, has decayed by :math:`e^{-7.9}` at :math:`t = 0.2`). With the splitting
correction (:func:`jvortex.bodies.fields.splitting_slip`) the drag still moves with :math:`\nu\Delta t/h^2`
at :math:`\phi = 0.2` (a/h = 16: -1.1 %, -2.7 %, -5.1 % at 0.1, 0.4, 1.6), hence ``c_dt = 0.1`` for :math:`\phi \ge 0.1` and 0.4 below (the dilute arrays are less sensitive:
-1.1 % at :math:`\phi = 0.05`, a/h = 16, ``c_dt = 0.4``).
"""

from __future__ import annotations

import math
import os

import jax.numpy as jnp
import numpy as np

from jvortex import solver
from jvortex.app.cases.base import Case, Check, Setup, Validation, steps_for
from jvortex.app.plotting import figure, legend_once, save
from jvortex.app.runner import run_setup
from jvortex.bodies.motions import Body, Fixed, Free
from jvortex.bodies.shapes import Circle
from jvortex.core.grid import Grid

CITATION = ("Sangani & Acrivos (1982), Slow flow past periodic arrays of cylinders with application to heat "
            "transfer, Int. J. Multiphase Flow 8, 193-206 (table 1; dilute series after Hasimoto (1959), J. Fluid "
            "Mech. 5, 317-328)")
TOLERANCE = 0.02


def sangani_acrivos_series(phi):
    r"""The dilute square-array series :math:`K = 4\pi/(-\tfrac12\ln\phi - 0.738 + \phi - 0.887\phi^2 +
    2.039\phi^3)` (Sangani & Acrivos 1982, eq. for the square array; Hasimoto 1959's first terms)."""
    return 4 * math.pi / (-0.5 * math.log(phi) - 0.738 + phi - 0.887 * phi**2 + 2.039 * phi**3)


#: :math:`K = F/(\mu U)` against the solid fraction: table 1 of Sangani & Acrivos (1982) at 0.05, 0.1, 0.2,
#: their dilute series at 0.01.
SANGANI_ACRIVOS = {0.01: sangani_acrivos_series(0.01), 0.05: 15.56, 0.1: 24.83, 0.2: 51.53}

DEFAULTS = {"phi": 0.05, "a_h": 16.0, "length": 1.0, "u": 0.01, "nu": 1.0, "c_dt": 0.1, "t_end": 0.2,
            "free": False, "density": 2.0, "lam": 1e8, "splitting_correction": True,
            "n_saves": 10}
# (phi, c_dt, a/h, checked): the dense arrays are the most sensitive to the time step and to h (see the module
# docstring): phi = 0.2 is checked at a/h = 24 (-1.7 %) and reported at 16 (-2.4 %)
FULL = {"fractions": ((0.01, 0.4, 16.0, True), (0.05, 0.4, 16.0, True), (0.1, 0.1, 16.0, True),
                      (0.2, 0.1, 16.0, False), (0.2, 0.1, 24.0, True)),
        "free": ((0.05, 0.4, 16.0, True),)}
# The quick variant: phi = 0.05 at a/h = 8 against the reference with a tolerance for the coarse grid, 6 % (measured
# -4.2 %; a penalization that leaves the disc out, or a drag measured on half the force, misses it by far).
QUICK = {"fractions": ((0.05, 0.4, 8.0, True),), "free": ()}
QUICK_TOLERANCE = 0.06


def radius(p) -> float:
    """The disc's radius :math:`a = L\\sqrt{\\phi/\\pi}`."""
    return p["length"] * math.sqrt(p["phi"] / math.pi)


def setup(p) -> Setup:
    r"""One disc at the centre of the periodic cell, :math:`h = a/` ``a_h`` rounded to a whole number of
    cells across :math:`L`; fixed in a mean flow :math:`U\hat x`, or (``free``) released from rest under the
    gravity that makes its terminal velocity :math:`U` by the reference drag (:func:`gravity_for`)."""
    a = radius(p)
    n = int(round(p["length"] / (a / p["a_h"])))
    L = p["length"]
    grid = Grid((n, n), (-L / 2, -L / 2), (L / 2, L / 2), "periodic")
    config = solver.Config(grid, splitting_correction=p["splitting_correction"])
    dt_max = p["c_dt"] * grid.h**2 / p["nu"]
    n_steps, save_every, dt = steps_for(p["t_end"], dt_max, n_saves=p["n_saves"])
    if p["free"]:
        disc = Body(Circle(jnp.asarray(a)), Free(jnp.zeros(2), density=jnp.asarray(p["density"])))
        params = solver.make_params(p["nu"], dt, bodies=[disc], lam=p["lam"], gravity=(-gravity_for(p), 0.0))
    else:
        disc = Body(Circle(jnp.asarray(a)), Fixed(jnp.zeros(2)))
        params = solver.make_params(p["nu"], dt, (p["u"], 0.0), bodies=[disc], lam=p["lam"])
    state = solver.init_state(config, np.zeros(grid.shape, np.float32), bodies=params.bodies)
    return Setup(config, state, params, n_steps, save_every, {"u_ref": p["u"], "length": 2 * a, "vmax": 50 * p["u"]})


def gravity_for(p) -> float:
    r"""The gravity :math:`g = \mu K U/((\rho_s/\rho_f - 1)\pi a^2)` under which a free disc of the array
    settles at :math:`U` if its drag is the reference's."""
    return p["nu"] * SANGANI_ACRIVOS[p["phi"]] * p["u"] / ((p["density"] - 1) * math.pi * radius(p) ** 2)


def drag_coefficient(p, hist) -> tuple[np.ndarray, np.ndarray]:
    r"""``(t, K)``: :math:`K = F/(\mu U)` of every step. Fixed: :math:`F` the penalization force on the disc;
    free: the terminal balance :math:`K = (\rho_s/\rho_f - 1)\pi a^2 g/(\mu V)` with the disc's speed :math:`V`."""
    t = np.asarray(hist["series"]["t"])
    if p["free"]:
        V = -np.asarray(hist["series"]["velocity"])[:, 0, 0]
        g = gravity_for(p)
        return t, (p["density"] - 1) * math.pi * radius(p) ** 2 * g / (p["nu"] * np.where(V > 0, V, np.nan))
    F = np.asarray(hist["series"]["force"])[:, 0, 0]
    return t, F / (p["nu"] * p["u"])


def effective_radius(p, K) -> float:
    r"""The radius :math:`a'` whose reference drag is :math:`K`: :math:`1/K` of the dilute series is
    :math:`-\ln a/(2\pi) + \text{const}`, so :math:`a' = a\exp(4\pi(1/K_\mathrm{ref} - 1/K))` to first order."""
    return radius(p) * math.exp(4 * math.pi * (1 / SANGANI_ACRIVOS[p["phi"]] - 1 / K))


def run_one(p):
    """``(setup, state, history, K)``: one run and its final drag :math:`K` (the mean over the last save
    interval, by which time it is steady to 1e-5)."""
    s = setup(p)
    state, hist = run_setup(s, progress=False, desc=f"Stokes array phi = {p['phi']:g}")
    t, K = drag_coefficient(p, hist)
    return s, state, hist, float(np.nanmean(K[-s.save_every:])), (t, K)


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    r"""Fixed discs at :math:`\phi` = 0.01, 0.05, 0.1 (a/h = 16) and 0.2 (a/h = 24; 16 reported) and a free one
    at 0.05 (a/h = 16) against Sangani & Acrivos (1982), within 2 %; ``quick``: :math:`\phi = 0.05` at a/h = 8
    within 6 %. Reports the effective radius :math:`a' - a` in grid spacings. Draws ``<outdir>/stokes-array.png``.
    """
    spec = QUICK if quick else FULL
    runs = [(*r, False) for r in spec["fractions"]] + [(*r, True) for r in spec["free"]]
    checks, rows, curves = [], [], []
    for phi, c_dt, a_h, checked, free in runs:
        p = CASE.params({"phi": phi, "a_h": a_h, "free": free, "c_dt": c_dt})
        s, state, hist, K, (t, Kt) = run_one(p)
        ref = SANGANI_ACRIVOS[phi]
        kind = "free (settling)" if free else "fixed"
        tol = QUICK_TOLERANCE if quick else TOLERANCE
        if checked:
            checks.append(Check(f"{'quick: ' if quick else ''}K = F/(mu U), phi = {phi:g}, {kind} (a/h = {a_h:g})", K,
                                round(ref, 3), f"within {tol:.0%}", abs(K / ref - 1) <= tol))
        h = s.config.grid.h
        rows.append({"phi": phi, "disc": kind, "a_over_h": round(radius(p) / h, 2), "grid": list(s.config.grid.shape),
                     "dt": float(s.params.dt), "nu_dt_over_h2": c_dt, "steps": int(state.step), "K": round(K, 3), "K_reference": round(ref, 3),
                     "error": round(K / ref - 1, 4),
                     "effective_radius_minus_a_in_h": round((effective_radius(p, K) - radius(p)) / h, 3),
                     "Re": round(2 * radius(p) * p["u"] / p["nu"], 5), "wall_time_s": round(hist["wall_time"], 1)})
        curves.append((phi, f"{kind}, a/h = {a_h:g}", t, Kt / ref))
    fig, axes = figure(1, 2, figsize=(12, 4))
    phis = np.geomspace(0.01, 0.2, 50)
    axes[0].plot(phis, [sangani_acrivos_series(f) for f in phis], "k-", lw=0.8, label="dilute series (Sangani & Acrivos)")
    axes[0].plot(list(SANGANI_ACRIVOS), list(SANGANI_ACRIVOS.values()), "ks", mfc="none", label="Sangani & Acrivos table 1")
    for r in rows:
        axes[0].plot(r["phi"], r["K"], "o" if r["disc"] == "fixed" else "^", color="C0" if r["disc"] == "fixed" else "C3",
                     label=f"jvortex, {r['disc']}")
    legend_once(axes[0], fontsize=8)
    axes[0].set(xscale="log", yscale="log", xlabel="solid fraction phi", ylabel="K = F / (mu U)",
                title="square array of discs in Stokes flow")
    for phi, kind, t, k in curves:
        axes[1].plot(t, k, label=f"phi = {phi:g}, {kind}")
    axes[1].axhspan(1 - TOLERANCE, 1 + TOLERANCE, color="0.85", zorder=0, label="+-2 %")
    axes[1].set(xlabel="t", ylabel="K / K_ref", ylim=(0.8, 1.1), title="approach to the steady drag")
    axes[1].legend(fontsize=7)
    fig_path = save(fig, os.path.join(outdir, "stokes-array.png"))
    return Validation("stokes-array", CITATION, checks, fig_path, rows)


CASE = Case(
    name="stokes-array",
    description="Stokes flow through a square array of discs, fixed and settling (Sangani & Acrivos 1982)",
    defaults=DEFAULTS,
    setup=setup,
    validate=validate,
)
