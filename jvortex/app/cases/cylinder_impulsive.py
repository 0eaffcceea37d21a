r"""Impulsively started circular cylinder at Re = 550 and 3000: drag against time.

The classic test of a vortex method with a body (Koumoutsakos & Leonard
1995): the free stream switches on at t = 0 around a fixed cylinder and the
drag coefficient :math:`C_D = F_x/(\tfrac12\rho U^2 D)` is followed to
:math:`T = tU/R = 6`. jvortex measures it twice, by the penalization momentum
exchange and by the vortical impulse (:mod:`jvortex.bodies.penalization`,
:func:`jvortex.core.diagnostics.impulse_force`).

Reference: the digitised curves below (Koumoutsakos & Leonard 1995, via the
cuIBM validation data) and, for T < 0.1, the Collins & Dennis (1973) series
:math:`C_D \approx 2\sqrt{8\pi/(Re\,T)}`.
"""

from __future__ import annotations

import os

import numpy as np

from jvortex.app.cases import cylinder
from jvortex.app.cases.base import Case, Check, Validation
from jvortex.app.plotting import figure, plot_vorticity, save
from jvortex.app.runner import run_setup

CITATION = (
    "P. Koumoutsakos & A. Leonard (1995), High-resolution simulations of the flow around an impulsively started "
    "cylinder using vortex methods, J. Fluid Mech. 296, 1-38 (curves digitised in the cuIBM repository, "
    "barbagroup/cuIBM, validation-data/cylinderRe{550,3000}-KL95.txt); early times: W. M. Collins & S. C. R. "
    "Dennis (1973), J. Fluid Mech. 60, 105-127."
)

# (T = tU/R, C_D) digitised from Koumoutsakos & Leonard (1995), figs. 4 (Re 550) and 6 (Re 3000).
KL95 = {
    550: np.array([
        (0.04675, 1.85679), (0.06966, 1.62464), (0.09292, 1.43892), (0.11647, 1.29188), (0.14031, 1.18352),
        (0.18055, 1.07127), (0.22090, 0.97449), (0.27781, 0.89316), (0.34298, 0.81955), (0.44930, 0.75361),
        (0.61327, 0.70691), (0.79399, 0.70274), (1.06549, 0.75258), (1.30433, 0.82956), (1.55155, 0.92973),
        (1.79054, 1.02604), (2.01306, 1.11852), (2.21895, 1.18394), (2.44943, 1.24159), (2.69616, 1.27599),
        (2.89343, 1.28727), (3.09883, 1.28693), (3.31232, 1.27110), (3.60789, 1.24353), (3.95273, 1.21201),
        (4.33858, 1.17269), (4.80663, 1.13710), (5.30756, 1.10532), (5.84133, 1.06962), (6.20271, 1.05354),
        (6.56410, 1.03747), (6.98299, 1.02130)]),
    3000: np.array([
        (0.03102, 0.85895), (0.04964, 0.73851), (0.06825, 0.64025), (0.10548, 0.54517), (0.16132, 0.45642),
        (0.24199, 0.38669), (0.34747, 0.33914), (0.47777, 0.31379), (0.60807, 0.30745), (0.76319, 0.32647),
        (0.92451, 0.36133), (1.04240, 0.39937), (1.18511, 0.45325), (1.31541, 0.51664), (1.43330, 0.58637),
        (1.57601, 0.67512), (1.71251, 0.77021), (1.84281, 0.86212), (1.96691, 0.94453), (2.06618, 0.99842),
        (2.19028, 1.05547), (2.40124, 1.11569), (2.61220, 1.14105), (2.74871, 1.15055), (2.85419, 1.16006),
        (2.95346, 1.18225), (3.05895, 1.21395), (3.17063, 1.25832), (3.26370, 1.29952), (3.38780, 1.35024),
        (3.48707, 1.38827), (3.58014, 1.41046), (3.67942, 1.42314), (3.77870, 1.41997), (3.91520, 1.39778),
        (4.10755, 1.35024), (4.30610, 1.31220), (4.47983, 1.28051), (4.71562, 1.23613), (4.92658, 1.20444),
        (5.11892, 1.17908), (5.27404, 1.15372), (5.40434, 1.12520), (5.52223, 1.09667), (5.66494, 1.06498),
        (5.77663, 1.04913), (5.89452, 1.03962), (5.99380, 1.03645)]),
}

# Tolerances of the issue: mean absolute deviation over 1 <= T <= 6 as a fraction of the reference,
# drag minimum and main peak within dT, and the two force measurements within 2 % for T >= 1.
MAD_TOL = {550: 0.05, 3000: 0.08}
DT_TOL = 0.2
AGREE_TOL = 0.02
# Where the reference's minimum and main peak are searched (T ranges).
MIN_RANGE, PEAK_RANGE = (0.3, 2.0), {550: (1.5, 5.0), 3000: (3.2, 5.0)}
# Full validation resolutions (grid points per diameter) and boxes; quick: a coarse Re 550 smoke run.
# Two penalization updates per step (Config.penalization_iterations): one leaves a slip that biases
# C_D by +3-5 % at any resolution (measured: D/64 MAD 4.5 %, D/128 3.8 %); two give 3.0 % and 2.3 %.
FULL = {550: {"resolution": 128, "iterations": 2},
        3000: {"resolution": 192, "iterations": 2, "x0": -1.0, "x1": 3.5, "y0": -1.25, "y1": 1.25}}
QUICK = {"re": 550.0, "resolution": 32, "t_end": 3.0, "iterations": 2}
QUICK_MAD_TOL = 0.15  # the coarse pipeline check (D/32 leaves the boundary layer under-resolved)


def collins_dennis(re, T):
    r"""Leading term of the Collins & Dennis (1973) small-time series, :math:`C_D = 2\sqrt{8\pi/(Re\,T)}`."""
    return 2 * np.sqrt(8 * np.pi / (re * np.asarray(T)))


def _extremum(T, c, rng, kind):
    keep = (T >= rng[0]) & (T <= rng[1])
    i = np.argmin(c[keep]) if kind == "min" else np.argmax(c[keep])
    return float(T[keep][i]), float(c[keep][i])


def compare(re, T, c_pen, c_imp):
    """The checks of one run against the reference at ``re`` (550 or 3000)."""
    ref = KL95[int(re)]
    Tr, Cr = ref[:, 0], ref[:, 1]
    sel = (Tr >= 1.0) & (Tr <= 6.0)
    ours = np.interp(Tr[sel], T, c_pen)
    mad = float(np.mean(np.abs(ours - Cr[sel]) / Cr[sel]))
    out = {"mad": mad}
    out["t_min"], out["c_min"] = _extremum(T, c_pen, MIN_RANGE, "min")
    out["t_peak"], out["c_peak"] = _extremum(T, c_pen, PEAK_RANGE[int(re)], "max")
    out["ref_t_min"], out["ref_c_min"] = _extremum(Tr, Cr, MIN_RANGE, "min")
    out["ref_t_peak"], out["ref_c_peak"] = _extremum(Tr, Cr, PEAK_RANGE[int(re)], "max")
    sel = (T >= 1.0) & (T <= 6.0)
    out["agreement"] = float(np.max(np.abs(c_pen[sel] - c_imp[sel]) / np.abs(c_pen[sel])))
    Te = np.linspace(0.05, 0.1, 11)
    out["early"] = float(np.mean(np.abs(np.interp(Te, T, c_pen) / collins_dennis(re, Te) - 1)))
    return out


def setup(p):
    r"""The impulsively started cylinder (:func:`jvortex.app.cases.cylinder.setup`, :math:`D = 1`,
    :math:`U_\infty = (1, 0)`, :math:`\nu = 1/Re`), starting from the sheet of the impulsive start.
    """
    return cylinder.setup(p)


def run(p, progress=False):
    r"""Run the case of parameters ``p`` to its end.

    Returns ``(setup, final_state, history, (T, C_pen, C_imp))``: the drag coefficient
    :math:`C_D = F_x/(\tfrac12\rho U^2 D)` of every step by momentum exchange and by the vortical
    impulse, against :math:`T = tU/R` (:func:`jvortex.app.cases.cylinder.drag_history`).
    """
    s = setup(p)
    state, hist = run_setup(s, progress=progress, desc=f"cylinder Re {p['re']:g}")
    T, c_pen, c_imp = cylinder.drag_history(hist["series"], float(s.params.dt), cylinder.initial_impulse(s))
    return s, state, hist, (T, c_pen, c_imp)


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    r""":math:`C_D(T)` against Koumoutsakos & Leonard (1995, J. Fluid Mech. 296): Re 550 at D/128 and
    Re 3000 at D/192, two penalization updates per step, to :math:`T = 6`; ``quick``: Re 550 at D/32.

    Checks: the mean of :math:`|C_D - C_D^{KL}|/C_D^{KL}` over :math:`1 \le T \le 6` (at most 5 % at
    Re 550, 8 % at Re 3000, 15 % quick); in the full run the times of the drag minimum and of the main
    peak within 0.2 of the reference's; at Re 550 the momentum-exchange and vortical-impulse drags
    within 2 % for :math:`T \ge 1`. The deviation from Collins & Dennis (1973) over
    :math:`0.05 \le T \le 0.1` is reported in the table. Draws ``<outdir>/cylinder-impulsive.png`` and a
    vorticity picture per Reynolds number.
    """
    runs = [(550, dict(QUICK))] if quick else [(re, {"re": float(re), **FULL[re]}) for re in (550, 3000)]
    checks, rows = [], []
    fig, axes = figure(1, len(runs), figsize=(6.5 * len(runs), 4.5), squeeze=False)
    for ax, (re, over) in zip(axes[0], runs):
        p = CASE.params(over)
        s, state, hist, (T, c_pen, c_imp) = run(p)
        r = compare(re, T, c_pen, c_imp)
        tag = f"Re {re}, D/h = {p['resolution']}"
        mad_tol = QUICK_MAD_TOL if quick else MAD_TOL[re]
        checks.append(Check(f"{tag}: mean |C_D - KL95|/KL95 over 1 <= T <= 6", r["mad"], "KL95",
                            f"<= {mad_tol:g}", r["mad"] <= mad_tol))
        if not quick:
            checks.append(Check(f"{tag}: T of the drag minimum", r["t_min"], r["ref_t_min"], f"within {DT_TOL}",
                                abs(r["t_min"] - r["ref_t_min"]) <= DT_TOL))
            checks.append(Check(f"{tag}: T of the main drag peak", r["t_peak"], r["ref_t_peak"], f"within {DT_TOL}",
                                abs(r["t_peak"] - r["ref_t_peak"]) <= DT_TOL))
        if re == 550:
            checks.append(Check(f"{tag}: momentum exchange vs vortical impulse, max rel. difference for T >= 1",
                                r["agreement"], 0.0, f"<= {AGREE_TOL:g}", r["agreement"] <= AGREE_TOL))
        rows.append({"re": re, "resolution": p["resolution"], "dt": float(s.params.dt), "steps": int(state.step),
                     "wall_time_s": round(hist["wall_time"], 1), **{k: round(v, 4) for k, v in r.items()}})
        ref = KL95[re]
        ax.plot(ref[:, 0], ref[:, 1], "ko", ms=3, label="Koumoutsakos & Leonard 1995")
        ax.plot(T, c_pen, "C0-", lw=1.2, label="jvortex, momentum exchange")
        ax.plot(T, c_imp, "C1--", lw=1.0, label="jvortex, vortical impulse")
        Te = np.linspace(0.02, 0.3, 50)
        ax.plot(Te, collins_dennis(re, Te), "k:", lw=0.8, label="Collins & Dennis (T < 0.1)")
        ax.set(xlim=(0, 6.2), ylim=(0, 2.0), xlabel="T = tU/R", ylabel="C_D",
               title=f"impulsively started cylinder, {tag}")
        ax.legend(fontsize=8)
        png = os.path.join(outdir, f"cylinder-impulsive-re{re}-vorticity.png")
        plot_vorticity(s.config.grid, state.omega, png, f"vorticity at T = {2 * float(state.t):.2f}, {tag}",
                       bodies=s.params.bodies, t=float(state.t), vmax=20.0)
    fig_path = save(fig, os.path.join(outdir, "cylinder-impulsive.png"))
    notes = ("quick: a coarse D/32 run at Re 550 (pipeline check, looser tolerance)" if quick else
             "early-time deviation from Collins & Dennis over 0.05 <= T <= 0.1 is reported in the table ('early')")
    return Validation("cylinder-impulsive", CITATION, checks, fig_path, rows, notes)


CASE = Case(
    name="cylinder-impulsive",
    description="impulsively started cylinder (Re 550 default, 3000), C_D(T) against Koumoutsakos & Leonard 1995",
    defaults=dict(cylinder.DEFAULTS, iterations=2),
    setup=setup,
    validate=validate,
)
