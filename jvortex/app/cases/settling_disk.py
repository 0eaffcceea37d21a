r"""A single disc settling in a closed 2 x 6 channel (Glowinski et al. 2001; Wan & Turek 2006).

Setup (cgs): channel (0, 2) x (0, 6), closed; disc of diameter 0.25 released
from rest at (1, 4); :math:`\rho_f = 1`, :math:`\rho_s = 1.25`,
:math:`\nu = 0.1`, :math:`g = 981`. Measured: the largest settling velocity
as a Reynolds number :math:`Re_\max = U_\max d/\nu`, and, from an off-centre
start at ``x_offset``, the lateral drift towards the centreline.

A second run is the confined settling cylinder of Wachs (2009, Computers &
Fluids 38, 1608-1628): channel 4d wide, d = 1, :math:`\nu = 0.008088`,
g = 10, :math:`\rho_s/\rho_f = 1.5`, terminal Re = 259.5 and
:math:`C_D = 1.785` (the numbers of the issue; we could not read the paper).
The disc falls from rest on the axis of a closed 4 x ``wachs_height``
channel; its wake starts shedding after about 10 time units and the disc
then oscillates about the axis: the terminal Reynolds number is the mean of
:math:`|V_y| d/\nu` over the last 40 % of the run, tolerance 3 %.

Reference: :math:`Re_\max \approx 17.3` (17.15-17.45 over the published
meshes of Wan & Turek 2006 and Glowinski et al. 2001), tolerance 3 %. These
values are quoted by other solvers' validation suites (docs/references/
free_bodies.md); we could not read the papers' tables. Our own flow solver
gives a drag coefficient of 2.64 for a disc driven at the reference velocity
6.92 in this channel (2.20 unbounded, against Dennis & Chang's 2.19), so
the reference velocity would need a drag below the unbounded one; see the
README.
"""

from __future__ import annotations

import os

import numpy as np

from jvortex.app.cases import sedimentation
from jvortex.app.cases.base import Case, Check, Validation
from jvortex.app.plotting import bodies_now, figure, plot_trajectories, save
from jvortex.app.runner import run_setup

CITATION = ("Glowinski, Pan, Hesla, Joseph & Periaux (2001), J. Comput. Phys. 169, 363-426; Wan & Turek (2006), "
            "Int. J. Numer. Meth. Fluids 51, 531-566 (values as quoted in docs/references/free_bodies.md); "
            "Wachs (2009), Computers & Fluids 38, 1608-1628 (values as given in the issue)")
RE_MAX = 17.3
RE_RANGE = (17.15, 17.45)
TOLERANCE = 0.03

WACHS_RE = 259.5
WACHS = {"d": 1.0, "nu": 0.008088, "g": 10.0, "density": 1.5, "width": 4.0, "dt_max": 0.05}

DEFAULTS = dict(sedimentation.DEFAULTS, nu=0.1, density=1.25, t_end=0.5, x0=1.0, y0=4.0, x_offset=0.2,
                wachs_height=60.0, wachs_t_end=25.0)
FULL = {"resolution": 16}
# The quick variant: the centred start at d/h = 8 to t = 0.3 s (the disc is within 2 % of its largest speed),
# compared with the full run over the same 0.3 s. The band centres are the full validation's centred run
# (d/h = 16, float32; `jvortex validate settling-disk` reports them in its table as Re_max_0.3s, fall_0.3s):
# the largest Re = U d/nu up to t = 0.3 s, 14.229, and the distance fallen by t = 0.3 s, 1.3396 cm. The same
# run at d/h = 12 gave 14.287 and 1.3483, at d/h = 8 14.353 and 1.3604 (+0.9 % and +1.6 %). Bands: 2 % on Re
# and 3 % on the fall, about twice the d/h = 8 to 16 difference. Broken on purpose (tests/app/test_quick_checks.py,
# float32), the coupling fails both: with the fluid's force on the disc halved Re reaches 22.8 and the disc falls
# 2.16 cm; with gravity doubled 23.0 and 2.33 cm; a disc 2 % too dense 15.35 (+7.9 %) and 1.467 cm (+9.5 %); a disc
# that ignores the flow falls freely until it outruns the remesher and the run stops with a SimulationError.
QUICK = {"resolution": 8, "t_end": 0.3}
QUICK_T = 0.3
QUICK_REF = {"Re_max": 14.229, "fall": 1.3396}
QUICK_BAND = {"Re_max": 0.02, "fall": 0.03}


def setup(p):
    r"""One free disc released from rest at ``(x0, y0)`` in the closed container of
    :mod:`jvortex.app.cases.sedimentation` (2 x 6, d = 0.25, :math:`\rho_s = 1.25`, :math:`\nu = 0.1`,
    g = 981, cgs; Glowinski et al. 2001).
    """
    return sedimentation.setup(p, [(p["x0"], p["y0"])])


def quick_figures(t, X, V, p, until=QUICK_T):
    r"""``(Re_max, fall)``: the largest :math:`Re = |V_y| d/\nu` up to ``until`` and the distance the disc has
    fallen from its start ``p["y0"]`` by then (from its series ``t``, ``X``, ``V``), the figures the quick
    validation compares."""
    upto = t <= until * (1 + 1e-6)
    return float(np.max(-V[upto, 1]) * p["d"] / p["nu"]), float(p["y0"] - np.interp(until, t, X[:, 1]))


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    r"""The settling disc at d/h = 16 (``quick``: d/h = 8 to t = 0.3 s, centred start only).

    Checks: :math:`Re_\max = U_\max d/\nu` within 3 % of 17.3 (Glowinski et al. 2001; Wan & Turek
    2006, as quoted by other suites); a start ``x_offset`` off the axis drifts towards it; and
    Wachs's (2009) confined cylinder (channel 4d, :math:`\rho_s/\rho_f = 1.5`): the terminal Reynolds
    number, the mean of :math:`|V_y|d/\nu` over the last 40 % of the run, within 3 % of 259.5 (the
    table also gives :math:`C_D = (\rho_s/\rho_f - 1)g\pi d/(2U^2)`). ``quick``: the centred start at
    d/h = 8 to t = 0.3 s; its largest Re within 2 % and the distance it has fallen within 3 % of the full run's
    figures over the same time (:data:`QUICK_REF`, :func:`quick_figures`). Draws ``<outdir>/settling-disk.png``
    and ``settling-disk-vorticity.png``.
    """
    p = CASE.params(QUICK if quick else FULL)
    runs = {}
    starts = (("centred", p["x0"]), ("off-centre", p["x0"] - p["x_offset"]))
    for name, x0 in starts[:1] if quick else starts:  # the quick check runs the centred start only
        s = setup(dict(p, x0=x0))
        state, hist = run_setup(s, progress=False, desc=f"settling disc ({name})")
        t, X, V = sedimentation.disc_series(hist["series"], 1)
        runs[name] = (s, state, hist, t, X, V)
    s, state, hist, t, X, V = runs["centred"]
    re = float(np.max(-V[:, 1]) * p["d"] / p["nu"])
    _, _, hist_off, t_off, X_off, V_off = runs.get("off-centre", runs["centred"])
    drift0 = abs(p["x0"] - p["x_offset"] - 1.0)
    drift1 = abs(float(X_off[-1, 0]) - 1.0)
    re_q, fall_q = quick_figures(t, X, V, p)
    if quick:
        checks = [
            Check(f"quick (d/h = {p['resolution']}): largest Re up to t = {QUICK_T:g} s against the full run (d/h = "
                  f"{FULL['resolution']})", re_q, QUICK_REF["Re_max"], f"within {QUICK_BAND['Re_max']:.0%}",
                  abs(re_q / QUICK_REF["Re_max"] - 1) <= QUICK_BAND["Re_max"]),
            Check(f"quick (d/h = {p['resolution']}): distance fallen by t = {QUICK_T:g} s (cm) against the full run",
                  fall_q, QUICK_REF["fall"], f"within {QUICK_BAND['fall']:.0%}",
                  abs(fall_q / QUICK_REF["fall"] - 1) <= QUICK_BAND["fall"]),
        ]
    else:
        checks = [
            Check(f"Re_max = U_max d / nu (d/h = {p['resolution']})", re, RE_MAX, f"within {TOLERANCE:.0%}",
                  abs(re / RE_MAX - 1) <= TOLERANCE),
            Check("off-centre start drifts towards the centreline", drift1, drift0, "|x - 1| decreases",
                  drift1 < drift0),
        ]
    rows = [{"resolution": p["resolution"], "dt": float(s.params.dt), "steps": int(state.step), "Re_max": round(re, 3),
             "U_max": round(float(np.max(-V[:, 1])), 4), "Re_max_0.3s": round(re_q, 3),
             "fall_0.3s": round(fall_q, 4), "x_end_offcentre": None if quick else round(float(X_off[-1, 0]), 4),
             "wall_time_s": round(hist["wall_time"] + (0 if quick else hist_off["wall_time"]), 1)}]
    wachs = None
    if not quick:
        H = p["wachs_height"]
        pw = dict(p, **WACHS, height=H, t_end=p["wachs_t_end"], x0=WACHS["width"] / 2, y0=H - 3 * WACHS["d"])
        sw = setup(pw)
        state_w, hist_w = run_setup(sw, progress=False, desc="Wachs settling cylinder")
        tw, Xw, Vw = sedimentation.disc_series(hist_w["series"], 1)
        re_w = -Vw[:, 1] * pw["d"] / pw["nu"]
        late = tw >= 0.6 * tw[-1]
        re_t = float(np.mean(re_w[late]))
        u_t = re_t * pw["nu"] / pw["d"]
        cd = (pw["density"] - 1) * pw["g"] * np.pi * pw["d"] / (2 * u_t**2)
        checks.append(Check(f"Wachs (2009): terminal Re, mean over the last 40 % (d/h = {p['resolution']})", re_t, WACHS_RE,
                            f"within {TOLERANCE:.0%}", abs(re_t / WACHS_RE - 1) <= TOLERANCE))
        rows.append({"case": "Wachs 2009", "resolution": p["resolution"], "dt": float(sw.params.dt),
                     "steps": int(state_w.step), "Re_terminal": round(re_t, 2), "Re_min_max_late": [round(float(re_w[late].min()), 1), round(float(re_w[late].max()), 1)],
                     "C_D": round(float(cd), 4), "C_D_reference": 1.785, "wall_time_s": round(hist_w["wall_time"], 1)})
        wachs = (tw, re_w, Xw)
    fig, axes = figure(1, 3 if wachs else 2, figsize=(18 if wachs else 12, 4))
    axes[0].plot(t, -V[:, 1] * p["d"] / p["nu"], label="jvortex, centred")
    axes[0].plot(t_off, -V_off[:, 1] * p["d"] / p["nu"], "--", label="jvortex, off-centre")
    axes[0].axhspan(RE_MAX * (1 - TOLERANCE), RE_MAX * (1 + TOLERANCE), color="0.85", zorder=0,
                    label="Re_max 17.3 +- 3 % (Glowinski; Wan & Turek)")
    axes[0].set(xlabel="t (s)", ylabel="Re = |V_y| d / nu", title="settling disc, rho_s = 1.25, nu = 0.1")
    axes[0].legend(fontsize=8)
    axes[1].plot(t, X[:, 0], label="centred")
    axes[1].plot(t_off, X_off[:, 0], label="off-centre")
    axes[1].axhline(1.0, color="k", lw=0.5)
    axes[1].set(xlabel="t (s)", ylabel="x (cm)", title="lateral position")
    axes[1].legend(fontsize=8)
    if wachs:
        tw, re_w, Xw = wachs
        axes[2].plot(tw, re_w, label="jvortex")
        axes[2].axhspan(WACHS_RE * (1 - TOLERANCE), WACHS_RE * (1 + TOLERANCE), color="0.85", zorder=0,
                        label="Re 259.5 +- 3 % (Wachs 2009)")
        axes[2].axvline(0.6 * tw[-1], ls=":", color="k")
        axes[2].set(xlabel="t", ylabel="Re = |V_y| d / nu", title="confined cylinder, 4d channel, rho_s/rho_f = 1.5")
        axes[2].legend(fontsize=8)
    fig_path = save(fig, os.path.join(outdir, "settling-disk.png"))
    plot_trajectories(s.config.grid, state.omega, hist["series"], bodies_now(s.params, state),
                      os.path.join(outdir, "settling-disk-vorticity.png"), f"t = {float(state.t):.2f} s",
                      vmax=s.extras["vmax"])
    return Validation("settling-disk", CITATION, checks, fig_path, rows)


CASE = Case(
    name="settling-disk",
    description="a disc settling in a closed 2 x 6 channel (Glowinski et al. 2001; Wan & Turek 2006)",
    defaults=DEFAULTS,
    setup=setup,
    validate=validate,
)
