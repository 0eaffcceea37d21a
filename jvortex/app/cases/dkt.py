r"""Drafting, kissing and tumbling of two settling discs (Uhlmann 2005 setup).

Setup (cgs; Uhlmann 2005, J. Comput. Phys. 209, 448-476, also Koblitz et al.
2017, J. Comput. Phys. 343, 414-431): a closed channel 8d wide and 24d tall,
d = 0.25, :math:`\rho_s/\rho_f = 1.5`, :math:`\nu = 0.01`, g = 981; the
discs start 4d and 6d below the top, on the axis but for a lateral offset of
:math:`\pm d/250`. The trailing disc falls in the leading one's wake and
catches up (drafting), the two touch (kissing), and the pair turns across
the fall (tumbling).

Measured: the gap :math:`|X_1 - X_2| - d` at every step (it must stay >= 0:
no overlap), the kissing time (the gap first within twice the collision
range :math:`\varepsilon_c`) and the tumbling time (the line of centres turns
past 45 degrees from the vertical).
The published kissing time could not be found in a source we could read
(docs/references/free_bodies.md): it is reported, not checked.
"""

from __future__ import annotations

import os

import numpy as np

from jvortex.app.cases import sedimentation
from jvortex.app.cases.base import Case, Check, Validation
from jvortex.app.plotting import bodies_now, figure, plot_trajectories, save
from jvortex.app.runner import run_setup

CITATION = ("Uhlmann (2005), J. Comput. Phys. 209, 448-476; Koblitz, Lovett, Nikiforakis & Henshaw (2017), "
            "J. Comput. Phys. 343, 414-431 (setup); Glowinski et al. (2001), J. Comput. Phys. 169, 363-426")

DEFAULTS = dict(sedimentation.DEFAULTS, nu=0.01, density=1.5, t_end=0.4, resolution=16)
# d/h = 16 kisses at 0.164 s but reaches the floor before it tumbles; d/h = 24 kisses at 0.168 s and tumbles at 0.233 s
FULL = {"resolution": 24}
# The quick variant: d/h = 12 to t = 0.17 s, through the drafting and the approach (the kiss follows at
# 0.16-0.17 s), compared with the full run over the same time. The band centres are the full validation's run
# (d/h = 24, float32; `jvortex validate dkt` reports them in its table as t_approach and v_peak_trailing): the
# approach time, when the gap first falls below d/2, 0.1533 s, and the trailing disc's largest fall speed up to
# t = 0.17 s, 19.33 cm/s (Uhlmann 2005: 19.3 cm/s at t = 0.165 s). The same figures at d/h = 16, 12 and 10 were
# 0.1528, 0.1511 and 0.1539 s and 18.73, 18.38 and 18.04 cm/s. Bands: 0.005 s (3 %) on the approach time, twice
# the largest difference over d/h = 10-24; 7 % on the speed, 1.4 times the d/h = 12 deficit (-4.9 %; the speed
# converges slowly). (The collision force holds the discs about 2h apart, so a gap criterion finer than d/2
# is not reached at every resolution: at d/h = 10 the gap stays above d/4.) Broken on purpose
# (tests/app/test_quick_checks.py, float32), the coupling fails them: with the fluid's force on the discs halved
# the approach comes at 0.132 s and the speed peaks at 23.8 cm/s; with gravity doubled 0.105 s and 27.2 cm/s;
# discs 2 % too dense approach at 0.147 s (outside the band; the speed, 18.9 cm/s, is inside); discs that ignore
# the flow fall freely until they outrun the remesher and the run stops with a SimulationError.
QUICK = {"resolution": 12, "t_end": 0.17}
QUICK_T = 0.17
APPROACH = 0.5
QUICK_REF = {"t_approach": 0.1533, "v_peak": 19.33}
QUICK_BAND = {"t_approach": 0.005, "v_peak": 0.07}


def centres(p):
    r"""The discs' initial centres ``[leading, trailing]``: on the channel's axis :math:`x = W/2`
    offset by :math:`\mp d/250`, at 6d and 4d below the top (Uhlmann 2005).
    """
    d, top, x = p["d"], p["height"], p["width"] / 2
    return [(x - d / 250, top - 6 * d), (x + d / 250, top - 4 * d)]  # leading, trailing


def setup(p):
    r"""Two free discs released from rest at :func:`centres` in the closed container of
    :mod:`jvortex.app.cases.sedimentation` (8d x 24d, :math:`\rho_s/\rho_f = 1.5`, :math:`\nu = 0.01`,
    g = 981, cgs).
    """
    return sedimentation.setup(p, centres(p))


def events(t, X, d, eps_c):
    """``(gap, t_kiss, t_tumble)``: the gap at every step, the first time it is within ``2 eps_c``
    (where the collision force is appreciable; the elastic model holds the discs about ``eps_c`` apart),
    and the first time after that the line of centres is closer to horizontal than to vertical (the pair
    has turned across the fall) while both discs are more than ``2 d`` above the floor."""
    gap = np.linalg.norm(X[:, 0] - X[:, 1], axis=-1) - d
    kiss = np.nonzero(gap < 2 * eps_c)[0]
    t_kiss = float(t[kiss[0]]) if len(kiss) else float("nan")
    aloft = np.minimum(X[:, 0, 1], X[:, 1, 1]) > 2 * d
    across = np.abs(X[:, 1, 0] - X[:, 0, 0]) > np.abs(X[:, 1, 1] - X[:, 0, 1])
    after = np.nonzero(across & aloft & (t >= (t_kiss if len(kiss) else np.inf)))[0]
    t_tumble = float(t[after[0]]) if len(after) else float("nan")
    return gap, t_kiss, t_tumble


def quick_figures(t, X, V, d, until=QUICK_T):
    """``(t_approach, v_peak)``: the first time the gap is below ``APPROACH * d`` (NaN if never) and the trailing
    disc's largest fall speed up to ``until``, from the series ``t``, ``X``, ``V`` of ``[leading, trailing]``; the
    figures the quick validation compares."""
    gap = np.linalg.norm(X[:, 0] - X[:, 1], axis=-1) - d
    near = np.nonzero(gap < APPROACH * d)[0]
    upto = t <= until * (1 + 1e-6)
    return (float(t[near[0]]) if len(near) else float("nan")), float(np.max(-V[upto, 1, 1]))


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    r"""Drafting, kissing and tumbling at d/h = 24 to t = 0.4 s (``quick``: d/h = 12 to t = 0.17 s).

    Checks: no overlap (the gap :math:`|X_1 - X_2| - d \ge 0` at every step); in the full run, drafting
    (the trailing disc falls faster before the kiss), a kiss (:func:`events`: gap below
    :math:`2\varepsilon_c`) and a tumble after it. The kissing time is reported, not compared: no
    readable source gives it. ``quick``: the approach time (gap below d/2) within 0.005 s and the trailing
    disc's largest fall speed within 7 % of the full run's figures over the same time (:data:`QUICK_REF`,
    :func:`quick_figures`). Draws ``<outdir>/dkt.png`` and ``dkt-vorticity.png``.
    """
    p = CASE.params(QUICK if quick else FULL)
    s = setup(p)
    state, hist = run_setup(s, progress=False, desc="DKT")
    t = np.asarray(hist["series"]["t"])
    X = np.asarray(hist["series"]["position"])[:, 1:]
    V = np.asarray(hist["series"]["velocity"])[:, 1:]
    eps_c = p["collision_range"] * s.config.grid.h
    gap, t_kiss, t_tumble = events(t, X, p["d"], eps_c)
    before = t < (t_kiss if np.isfinite(t_kiss) else np.inf)
    drafting = bool(np.any(V[before, 1, 1] < V[before, 0, 1] - 1e-3 * sedimentation.u_ref(p)))
    checks = [Check("no overlap: minimum gap over all steps (cm)", float(gap.min()), 0.0, ">= 0", bool(gap.min() >= 0))]
    t_app, v_peak = quick_figures(t, X, V, p["d"])
    if quick:
        checks += [
            Check(f"quick (d/h = {p['resolution']}): approach time, gap first below d/2 (s), against the full run "
                  f"(d/h = {FULL['resolution']})", t_app, QUICK_REF["t_approach"],
                  f"within {QUICK_BAND['t_approach']:g} s",
                  bool(abs(t_app - QUICK_REF["t_approach"]) <= QUICK_BAND["t_approach"])),
            Check(f"quick (d/h = {p['resolution']}): trailing disc's largest fall speed up to t = {QUICK_T:g} s "
                  "(cm/s), against the full run", v_peak, QUICK_REF["v_peak"], f"within {QUICK_BAND['v_peak']:.0%}",
                  bool(abs(v_peak / QUICK_REF["v_peak"] - 1) <= QUICK_BAND["v_peak"])),
        ]
    else:
        checks += [
            Check("drafting: the trailing disc falls faster before the kiss", float(np.min(V[before, 1, 1] - V[before, 0, 1])),
                  "< 0", "trailing faster", drafting),
            Check("kissing time t_kiss (s; gap < 2 collision ranges) [reference not found: reported]", t_kiss, None,
                  "occurs", bool(np.isfinite(t_kiss))),
            Check("tumbling time (s; the line of centres past 45 deg, above the floor)", t_tumble, None,
                  "occurs after the kiss",
                  bool(np.isfinite(t_tumble))),
        ]
    rows = [{"resolution": p["resolution"], "dt": float(s.params.dt), "steps": int(state.step),
             "t_kiss": round(t_kiss, 4), "t_tumble": round(t_tumble, 4), "min_gap_over_d": round(float(gap.min() / p["d"]), 4),
             "t_approach": round(t_app, 4), "v_peak_trailing": round(v_peak, 3),
             "wall_time_s": round(hist["wall_time"], 1)}]
    fig, axes = figure(1, 2, figsize=(12, 4))
    for k, name in ((0, "leading"), (1, "trailing")):
        axes[0].plot(t, X[:, k, 1], label=f"{name}: y")
    axes[0].set(xlabel="t (s)", ylabel="height (cm)", title="DKT: heights")
    for tt, lab in ((t_kiss, "kiss"), (t_tumble, "tumble")):
        if np.isfinite(tt):
            axes[0].axvline(tt, ls=":", color="k")
            axes[0].text(tt, axes[0].get_ylim()[1], lab, va="top", fontsize=8)
    axes[0].legend(fontsize=8)
    axes[1].semilogy(t, np.maximum(gap, 1e-6) / p["d"])
    axes[1].axhline(eps_c / p["d"], ls="--", color="0.5", label="collision range")
    axes[1].axhline(APPROACH, ls=":", color="0.3", label="approach (gap d/2; the quick check's time)")
    axes[1].set(xlabel="t (s)", ylabel="gap / d", title="gap between the discs")
    axes[1].legend(fontsize=8)
    fig_path = save(fig, os.path.join(outdir, "dkt.png"))
    plot_trajectories(s.config.grid, state.omega, hist["series"], bodies_now(s.params, state),
                      os.path.join(outdir, "dkt-vorticity.png"), f"t = {float(state.t):.2f} s", vmax=s.extras["vmax"])
    return Validation("dkt", CITATION, checks, fig_path, rows,
                      notes="The published kissing time is not in a source we could read; it is reported, not checked.")


CASE = Case(
    name="dkt",
    description="drafting, kissing and tumbling of two settling discs (Uhlmann 2005 setup)",
    defaults=DEFAULTS,
    setup=setup,
    validate=validate,
)
