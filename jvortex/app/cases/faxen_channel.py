r"""A disc moving midway between two parallel walls at low Reynolds number: drag against Faxén (1946).

Setup: walls at :math:`y = \pm l` (one penalized slab spanning the periodic y edge), periodic along
the walls with period ``length`` :math:`\cdot\,l`, a disc of radius :math:`a` on the centreline, fluid of
:math:`\nu = \mu = 1`. The lab frame has the walls at rest, the disc moving at :math:`U` and no net
flux along the channel; the case runs in the disc's frame: the disc is fixed, the walls slide at
:math:`-U` and the box-mean velocity is held at :math:`-U` (the one-fluid box mean is zero in the lab
frame when the flux is). The holding force is a mean pressure gradient :math:`G`; it also pushes on
the disc, :math:`G\pi a^2`, which a period of ``length`` = 12 half-widths keeps below 0.6 % of the drag.
The drag is steady (to 1e-6) by :math:`t = 1` (``t_end`` 1.2).

* **Fixed** (prescribed) disc: the penalization force on it.
* **Free** disc of density ratio :math:`\rho_s/\rho_f` between vertical walls, settling under gravity
  (lab frame: walls at rest, box mean zero): at terminal velocity :math:`U_t` its weight less buoyancy
  :math:`(\rho_s/\rho_f - 1)\pi a^2 g` is the drag, :math:`\lambda = (\rho_s/\rho_f - 1)\pi a^2 g/(\mu U_t)`.

Reference: Faxén's (1946) series for a cylinder midway between plane walls,

.. math::  \lambda = \frac{F}{\mu U} = \frac{4\pi}{\ln(l/a) - 0.9157 + 1.7244(a/l)^2 - 1.7302(a/l)^4
           + 2.4056(a/l)^6 - 4.5913(a/l)^8},

with its range of validity (:math:`a/l \lesssim 0.5`) as collected by Ben Richou, Ambari & Naciri (2004,
Chem. Eng. Sci. 59, 3215-3222; the coefficients as that literature quotes them: we could not read the
papers here). Tolerance 3 % for :math:`a/l` = 0.1-0.3 at :math:`Re = 2aU/\nu \le 0.5` (the issue).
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
from jvortex.bodies.motions import Body, Fixed, Free, Sliding
from jvortex.bodies.shapes import Box, Circle
from jvortex.core.grid import Grid

CITATION = ("H. Faxén (1946), Proc. R. Swed. Acad. Eng. Sci. 187, 1-13 (series as collected by A. Ben Richou, "
            "A. Ambari & J. K. Naciri (2004), Chem. Eng. Sci. 59, 3215-3222)")
TOLERANCE = 0.03
FAXEN = (-0.9157, 1.7244, -1.7302, 2.4056, -4.5913)


def faxen(k):
    r"""Faxén's wall-corrected drag :math:`\lambda = F/(\mu U)` of a cylinder midway between walls,
    :math:`k = a/l` (module docstring)."""
    c0, c2, c4, c6, c8 = FAXEN
    return 4 * math.pi / (math.log(1 / k) + c0 + c2 * k**2 + c4 * k**4 + c6 * k**6 + c8 * k**8)


DEFAULTS = {"k": 0.2, "half_width": 1.0, "length": 12.0, "h": 1 / 64, "u": 0.01, "nu": 1.0, "c_dt": 0.4,
            "t_end": 1.2, "wall": 8, "free": False, "density": 2.0, "lam": 1e8, "splitting_correction": True,
            "n_saves": 10}
FULL = {"ratios": (0.1, 0.2, 0.3), "free": (0.2,), "h": 1 / 64}
# The quick variant: a/l = 0.3 at h = l/20 (a/h = 6) in a period of 8 half-widths, against Faxen's series with a
# tolerance for the coarse grid, 8 % (measured -5.3 %; the full run at a/h = 19.2: -2.2 %).
QUICK = {"ratios": (0.3,), "free": (), "h": 1 / 20, "length": 8.0, "t_end": 1.0}
QUICK_TOLERANCE = 0.08


def setup(p) -> Setup:
    r"""The channel of half-width :math:`l` and period ``length`` :math:`l`, walls ``wall`` cells thick,
    the disc at the origin; spacing ``h``, :math:`\nu\Delta t/h^2 \le` ``c_dt``."""
    l, h = p["half_width"], p["h"]
    L = p["length"] * l
    t = p["wall"] * h
    nx, ny = int(round(L / h)), int(round((2 * l + 2 * t) / h))
    grid = Grid((nx, ny), (-L / 2, -l - t), (-L / 2 + nx * h, -l - t + ny * h), "periodic")
    config = solver.Config(grid, splitting_correction=p["splitting_correction"])
    a = p["k"] * l
    U = p["u"]
    wall_y = l + t  # the slab spans the periodic y edge: its nearest image covers both walls
    dt_max = p["c_dt"] * h**2 / p["nu"]
    n_steps, save_every, dt = steps_for(p["t_end"], dt_max, n_saves=p["n_saves"])
    slab = Box((L, t))
    if p["free"]:
        walls = Body(slab, Fixed(jnp.array([0.0, wall_y])))
        disc = Body(Circle(jnp.asarray(a)), Free(jnp.zeros(2), density=jnp.asarray(p["density"])))
        params = solver.make_params(p["nu"], dt, bodies=[walls, disc], lam=p["lam"], gravity=(-gravity_for(p), 0.0))
    else:
        walls = Body(slab, Sliding(jnp.array([0.0, wall_y]), jnp.array([-U, 0.0])))
        disc = Body(Circle(jnp.asarray(a)), Fixed(jnp.zeros(2)))
        params = solver.make_params(p["nu"], dt, (-U, 0.0), bodies=[walls, disc], lam=p["lam"])
    state = solver.init_state(config, np.zeros(grid.shape, np.float32), bodies=params.bodies)
    if not p["free"]:
        state = solver.enforce_bodies(config, state, params, iterations=10)
    return Setup(config, state, params, n_steps, save_every, {"u_ref": U, "length": 2 * a, "vmax": 20 * U / a})


def gravity_for(p) -> float:
    r"""The gravity under which a free disc settles at :math:`U` if its drag is Faxén's."""
    a = p["k"] * p["half_width"]
    return p["nu"] * faxen(p["k"]) * p["u"] / ((p["density"] - 1) * math.pi * a**2)


def drag_coefficient(p, hist):
    r"""``(t, lambda)`` of every step: :math:`-F_x/(\mu U)` on the fixed disc; for the free one the terminal
    balance with its speed."""
    t = np.asarray(hist["series"]["t"])
    if p["free"]:
        V = -np.asarray(hist["series"]["velocity"])[:, 1, 0]
        a = p["k"] * p["half_width"]
        return t, (p["density"] - 1) * math.pi * a**2 * gravity_for(p) / (p["nu"] * np.where(V > 0, V, np.nan))
    return t, -np.asarray(hist["series"]["force"])[:, 1, 0] / (p["nu"] * p["u"])


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    r"""Fixed discs at :math:`a/l` = 0.1, 0.2, 0.3 and a free one at 0.2 (h = l/80) against Faxén's series,
    within 3 %; ``quick``: :math:`a/l = 0.3` at h = l/20 within 8 %. Draws ``<outdir>/faxen-channel.png``."""
    spec = QUICK if quick else FULL
    over = {k: v for k, v in spec.items() if k in DEFAULTS}
    runs = [(k, False) for k in spec["ratios"]] + [(k, True) for k in spec["free"]]
    checks, rows, curves = [], [], []
    for k, free in runs:
        p = CASE.params(dict(over, k=k, free=free))
        s = setup(p)
        state, hist = run_setup(s, progress=False, desc=f"Faxen a/l = {k:g}")
        t, lam_t = drag_coefficient(p, hist)
        lam = float(np.nanmean(lam_t[-s.save_every:]))
        ref = faxen(k)
        kind = "free (settling)" if free else "fixed"
        tol = QUICK_TOLERANCE if quick else TOLERANCE
        checks.append(Check(f"{'quick: ' if quick else ''}lambda = F/(mu U), a/l = {k:g}, {kind} "
                            f"(a/h = {k * p['half_width'] / p['h']:g})", lam, round(ref, 4), f"within {tol:.0%}",
                            abs(lam / ref - 1) <= tol))
        a = k * p["half_width"]
        rows.append({"a_over_l": k, "disc": kind, "a_over_h": round(a / p["h"], 2), "grid": list(s.config.grid.shape),
                     "dt": float(s.params.dt), "steps": int(state.step), "lambda": round(lam, 4),
                     "lambda_faxen": round(ref, 4), "error": round(lam / ref - 1, 4),
                     "Re": round(2 * a * p["u"] / p["nu"], 5), "wall_time_s": round(hist["wall_time"], 1)})
        curves.append((k, kind, t, lam_t / ref))
    fig, axes = figure(1, 2, figsize=(12, 4))
    ks = np.linspace(0.05, 0.5, 50)
    axes[0].plot(ks, [faxen(x) for x in ks], "k-", lw=0.8, label="Faxen (1946)")
    for r in rows:
        axes[0].plot(r["a_over_l"], r["lambda"], "o" if r["disc"] == "fixed" else "^",
                     color="C0" if r["disc"] == "fixed" else "C3", label=f"jvortex, {r['disc']}")
    legend_once(axes[0], fontsize=8)
    axes[0].set(xlabel="a / l", ylabel="lambda = F / (mu U)", title="disc midway between plane walls, Stokes flow")
    for k, kind, t, lam in curves:
        axes[1].plot(t, lam, label=f"a/l = {k:g}, {kind}")
    axes[1].axhspan(1 - TOLERANCE, 1 + TOLERANCE, color="0.85", zorder=0, label="+-3 %")
    axes[1].set(xlabel="t", ylabel="lambda / lambda_Faxen", ylim=(0.8, 1.1), title="approach to the steady drag")
    axes[1].legend(fontsize=7)
    fig_path = save(fig, os.path.join(outdir, "faxen-channel.png"))
    return Validation("faxen-channel", CITATION, checks, fig_path, rows)


CASE = Case(
    name="faxen-channel",
    description="a disc midway between two plane walls at low Re, fixed and settling (Faxen 1946)",
    defaults=DEFAULTS,
    setup=setup,
    validate=validate,
)
