r"""Periodic vortex shedding behind a circular cylinder at Re = 100.

The cylinder starts impulsively; a small vortex placed behind it at t = 0
(``kick``, circulation 0.2 UD) breaks the symmetry so that the Kármán street
develops within a few tens of time units. Over the last ``window`` time
units the case measures the mean drag coefficient, the lift amplitude
(half the peak-to-peak of C_L) and the Strouhal number fD/U from the lift's
zero crossings (:func:`jvortex.core.diagnostics.strouhal`).

Reference ranges (the issue's bands, covering e.g. Liu, Zheng & Sung 1998,
J. Comput. Phys. 139, 35-57: C_D 1.35, C_L ±0.339, St 0.164; Braza et al.
1986; Williamson 1996 (experiment, St 0.164); Le, Khoo & Peraire 2006):
mean C_D 1.32-1.40, C_L amplitude 0.30-0.34, St 0.160-0.170.
"""

from __future__ import annotations

import os

import numpy as np

from jvortex.app.cases import cylinder
from jvortex.app.cases.base import Case, Check, Validation
from jvortex.app.plotting import figure, plot_vorticity, save
from jvortex.app.runner import run_setup
from jvortex.core.diagnostics import force_coefficients, strouhal

CITATION = ("Liu, Zheng & Sung (1998), J. Comput. Phys. 139, 35-57; Williamson (1996), Annu. Rev. Fluid Mech. 28, "
            "477-539; Braza, Chassaing & Ha Minh (1986), J. Fluid Mech. 165, 79-130.")
CD_RANGE, CL_RANGE, ST_RANGE = (1.32, 1.40), (0.30, 0.34), (0.160, 0.170)
# D/32 (x1 = 20, t = 100, last 30 units): C_D 1.354, C_L amplitude 0.29999 (just below 0.30), St 0.1665.
FULL = {"resolution": 48, "t_end": 80.0, "window": 20.0}
QUICK = {"resolution": 16, "t_end": 40.0, "x1": 8.0, "window": 15.0, "smoothing": 1.0}

DEFAULTS = dict(cylinder.DEFAULTS, re=100.0, resolution=32, x0=-3.0, x1=20.0, y0=-4.0, y1=4.0, t_end=100.0,
                cfl=1.0, damping=16, window=30.0, kick=0.2, iterations=2, n_saves=40)


def setup(p):
    """The cylinder at Re 100 (:func:`jvortex.app.cases.cylinder.setup`) with the symmetry-breaking ``kick``
    vortex behind it, so that the Karman street develops early.
    """
    return cylinder.setup(p)


def measure(series, dt, window):
    r"""``(t, c, m)``: the force times :math:`t^n` (``series["t"] - dt``: a step's force is taken at its
    start), the coefficients :math:`(C_D, C_L) = F/(\tfrac12\rho U^2 D)` (:math:`U = D = 1`) of every
    step, and over the last ``window`` time units ``m = {"C_D": mean drag, "C_L_amplitude":``
    :math:`\tfrac12(\max C_L - \min C_L)`, ``"St":`` :math:`fD/U` from the lift's up-crossings
    (:func:`jvortex.core.diagnostics.strouhal`) ``}``.
    """
    t = np.asarray(series["t"]) - dt
    c = force_coefficients(np.asarray(series["force"])[:, 0], 1.0, 1.0)
    keep = t >= t[-1] - window
    cd = float(np.mean(c[keep, 0]))
    cl = c[keep, 1]
    amp = float(0.5 * (cl.max() - cl.min()))
    st = strouhal(t[keep], cl, 1.0, 1.0)
    return t, c, {"C_D": cd, "C_L_amplitude": amp, "St": st}


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    """The Re 100 vortex street at D/48 to t = 80, measured over the last 20 time units.

    Checks (bands covering Liu, Zheng & Sung 1998, Braza et al. 1986, Williamson 1996): mean
    :math:`C_D` in [1.32, 1.40], :math:`C_L` amplitude in [0.30, 0.34], Strouhal number in
    [0.160, 0.170]. ``quick`` (D/16, t = 40) checks that shedding started (amplitude above 0.05) with
    St within 20 % of 0.165. Draws ``<outdir>/cylinder-wake.png`` and ``cylinder-wake-vorticity.png``.
    """
    p = CASE.params(QUICK if quick else FULL)
    s = setup(p)
    state, hist = run_setup(s, progress=False, desc="cylinder Re 100")
    t, c, m = measure(hist["series"], float(s.params.dt), p["window"])
    tag = f"D/h = {p['resolution']}, last {p['window']:g} time units"
    if quick:
        checks = [Check("quick: shedding started (C_L amplitude > 0.05) and St within 20 % of 0.165", m["St"], 0.165,
                        "within 20 %", m["C_L_amplitude"] > 0.05 and abs(m["St"] / 0.165 - 1) < 0.2)]
    else:
        checks = [
            Check(f"mean C_D ({tag})", m["C_D"], list(CD_RANGE), f"in {list(CD_RANGE)}",
                  CD_RANGE[0] <= m["C_D"] <= CD_RANGE[1]),
            Check(f"C_L amplitude ({tag})", m["C_L_amplitude"], list(CL_RANGE), f"in {list(CL_RANGE)}",
                  CL_RANGE[0] <= m["C_L_amplitude"] <= CL_RANGE[1]),
            Check(f"Strouhal number ({tag})", m["St"], list(ST_RANGE), f"in {list(ST_RANGE)}",
                  ST_RANGE[0] <= m["St"] <= ST_RANGE[1]),
        ]
    rows = [{"resolution": p["resolution"], "box": [p["x0"], p["x1"], p["y0"], p["y1"]], "dt": float(s.params.dt),
             "steps": int(state.step), "wall_time_s": round(hist["wall_time"], 1),
             **{k: round(v, 4) for k, v in m.items()}}]
    fig, ax = figure(figsize=(10, 4))
    ax.plot(t, c[:, 0], label="C_D")
    ax.plot(t, c[:, 1], label="C_L")
    ax.axhspan(*CD_RANGE, color="0.85")
    for v in CL_RANGE:
        ax.axhline(v, color="0.6", ls=":")
        ax.axhline(-v, color="0.6", ls=":")
    ax.axvspan(t[-1] - p["window"], t[-1], color="C2", alpha=0.08, label="measured window")
    ax.set(ylim=(-1, 2.5), xlabel="t U/D", title=f"cylinder Re 100 ({tag}): C_D {m['C_D']:.3f}, "
           f"C_L amp. {m['C_L_amplitude']:.3f}, St {m['St']:.4f}")
    ax.legend()
    fig_path = save(fig, os.path.join(outdir, "cylinder-wake.png"))
    plot_vorticity(s.config.grid, state.omega, os.path.join(outdir, "cylinder-wake-vorticity.png"),
                   f"Re 100, t = {float(state.t):.0f}", bodies=s.params.bodies, t=float(state.t), vmax=3.0)
    return Validation("cylinder-wake", CITATION, checks, fig_path, rows)


CASE = Case(
    name="cylinder-wake",
    description="Karman vortex street behind a cylinder at Re 100: mean C_D, C_L amplitude, Strouhal",
    defaults=DEFAULTS,
    setup=setup,
    validate=validate,
)
