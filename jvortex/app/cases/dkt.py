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
References: the digitised curves of Uhlmann (2005, figs. 6-8) and of Koblitz et al. (2017, fig. 10) on
the same setup (``data/uhlmann2005-dkt``, from the Basilisk sandbox of A. Ghigo, repository
comphy-lab/basilisk-C, commit c7be0ade; see its README): fall position and velocity, lateral position
and velocity, angular velocity of both discs. Uhlmann's coordinates: x along gravity from the top wall,
y across from the centreline; ours: :math:`x_U = H - y`, :math:`y_U = x - W/2`, and the same sense of
rotation. Koblitz's are dimensionless with :math:`d`, :math:`u_\mathrm{ref} = \sqrt{\pi d(\rho_s/\rho_f - 1)g/2}`
and :math:`t_\mathrm{ref} = d/u_\mathrm{ref}`. The two references agree to an RMS of about
0.055 :math:`u_\mathrm{ref}` in fall velocity while the discs draft (:math:`t \le 0.15` s) and differ
by 0.10-0.18 :math:`u_\mathrm{ref}` over :math:`t \le 0.3` s: the checks are strictest in the drafting
phase (:func:`compare`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from jvortex.app.cases import sedimentation
from jvortex.app.cases.base import Case, Check, Validation
from jvortex.app.plotting import bodies_now, figure, plot_trajectories, save
from jvortex.app.runner import run_setup

CITATION = ("Uhlmann (2005), J. Comput. Phys. 209, 448-476 (figs. 6-8); Koblitz, Lovett, Nikiforakis & Henshaw "
            "(2017), J. Comput. Phys. 343, 414-431 (fig. 10); curves digitised in the Basilisk sandbox of A. Ghigo "
            "(comphy-lab/basilisk-C, commit c7be0ade)")
DATA = Path(__file__).parent / "data" / "uhlmann2005-dkt"
RMS_DRAFTING_TOL = 0.02  # RMS of the fall velocity over 0 <= t <= 0.15 s, in u_ref (the references' spread: 0.055)
KISS_TOL = 0.05  # relative, against Uhlmann's kiss time
PEAK_WIDEN = 0.05  # the band of the two references' peak fall speeds, widened by 5 %
T_DRAFTING, T_LONG = 0.15, 0.3

DEFAULTS = dict(sedimentation.DEFAULTS, nu=0.01, density=1.5, t_end=0.4, resolution=16)
# The full run is d/h = 48, the coarsest resolution at which every check passes: the leading disc's peak fall
# speed after the kiss converges slowly from below (12.78, 15.35, 16.39, 17.72 cm/s at d/h = 16, 24, 32, 48; the
# band starts at 17.13). Its onset is set by how long the kissing pair stays in line, and the pair turns early
# on coarse grids: the discs' offset of d/250 moves one node of the leading disc's rigid region across its edge,
# a lattice asymmetry that spins a lone disc at 0.5 rad/s by t = 0.05 s at d/h = 16 (none on the axis), and
# that falls with h (README "Free bodies"). Coarser runs are reported beside it.
FULL = {"resolution": 48}
REFINEMENT = (16, 24, 32)  # reported beside the full run
# The quick variant: d/h = 12 to t = 0.17 s, through the drafting and the approach (the kiss follows at
# 0.17 s), compared with the full run over the same time. The band centres are the full validation's run
# (d/h = 48, float32; `jvortex validate dkt` reports them in its table as t_approach and v_peak_trailing): the
# approach time, when the gap first falls below d/2, 0.1521 s, and the trailing disc's largest fall speed up to
# t = 0.17 s, 19.83 cm/s (Uhlmann 2005: 19.3 cm/s at t = 0.165 s). The quick run gives 0.1515 s and 17.87 cm/s
# (-9.9 %; the speed converges slowly: 18.61, 19.37, 19.59 at d/h = 16, 24, 32). Bands: 0.005 s (3 %) on the
# approach time; 11 % on the speed. (The collision force holds the discs about 2h apart, so a gap criterion
# finer than d/2 is not reached at every resolution: at d/h = 10 the gap stays above d/4.) Broken on purpose
# (tests/app/test_quick_checks.py, float32), the coupling fails them: with the fluid's force on the discs halved
# the approach comes early and the speed peaks far above the band (before this changes: 0.132 s and
# 23.8 cm/s; with gravity doubled 0.105 s and 27.2 cm/s; 2 % too dense, 0.147 s); discs that ignore the flow fall
# freely until they outrun the remesher and the run stops with a SimulationError.
QUICK = {"resolution": 12, "t_end": 0.17}
QUICK_T = 0.17
APPROACH = 0.5
QUICK_REF = {"t_approach": 0.1521, "v_peak": 19.83}
QUICK_BAND = {"t_approach": 0.005, "v_peak": 0.11}


def centres(p):
    r"""The discs' initial centres ``[leading, trailing]``: on the channel's axis :math:`x = W/2`
    offset by :math:`\mp d/250`, at 6d and 4d below the top (Uhlmann 2005).
    """
    d, top, x = p["d"], p["height"], p["width"] / 2
    return [(x - d / 250, top - 6 * d), (x + d / 250, top - 4 * d)]  # leading, trailing


def load_references(p):
    r"""The digitised curves in our units (cgs, s), ``{source: {quantity: {disc: (t, value)}}}`` for source
    ``"Uhlmann"`` and ``"Koblitz"``, quantity ``"fall_position"`` (from the top wall), ``"fall_velocity"``,
    ``"lateral_position"`` (from the centreline), ``"lateral_velocity"`` (Uhlmann only) and
    ``"angular_velocity"`` (Uhlmann only: Koblitz's is plotted in units we could not pin down), disc
    ``"leading"`` and ``"trailing"``."""
    d = p["d"]
    u_ref = sedimentation.u_ref(p)
    t_ref = d / u_ref

    def read(name):
        a = np.loadtxt(DATA / name)
        return a[np.argsort(a[:, 0])]

    out = {"Uhlmann": {}, "Koblitz": {}}
    for q, fig in (("fall_position", "6a"), ("fall_velocity", "6b"), ("lateral_position", "7a"),
                   ("lateral_velocity", "7b"), ("angular_velocity", "8")):
        out["Uhlmann"][q] = {k: tuple(read(f"Uhlmann2005-fig{fig}-{k}-particle.csv").T) for k in ("leading", "trailing")}
    scale = {"10a": lambda v: (v - 4) * d, "10c": lambda v: -v * d, "10d": lambda v: -v * u_ref}
    for q, fig in (("lateral_position", "10a"), ("fall_position", "10c"), ("fall_velocity", "10d")):
        out["Koblitz"][q] = {}
        for k in ("leading", "trailing"):
            a = read(f"Koblitz2017-fig{fig}-{k}-particle.csv")
            out["Koblitz"][q][k] = (a[:, 0] * t_ref, scale[fig](a[:, 1]))
    return out


def ours(t, X, V, W, p):
    """Our series in the references' quantities, ``{quantity: {disc: (t, value)}}`` (discs 0 = leading, 1 = trailing)."""
    H, half = p["height"], p["width"] / 2
    q = {"fall_position": lambda k: H - X[:, k, 1], "fall_velocity": lambda k: -V[:, k, 1],
         "lateral_position": lambda k: X[:, k, 0] - half, "lateral_velocity": lambda k: V[:, k, 0],
         "angular_velocity": lambda k: W[:, k]}
    return {name: {disc: (t, f(k)) for k, disc in enumerate(("leading", "trailing"))} for name, f in q.items()}


def rms(a, b, t0, t1, n=301):
    """The RMS difference of two curves ``(t, v)`` over ``[t0, t1]`` (both interpolated on ``n`` points)."""
    tt = np.linspace(t0, t1, n)
    return float(np.sqrt(np.mean((np.interp(tt, *a) - np.interp(tt, *b)) ** 2)))


def kiss_time(fall):
    """The first time the fall-direction separation of the two discs is one diameter or less (the
    references' "kiss"), from ``fall = {disc: (t, fall_position)}``; linear in between samples."""
    tl, xl = fall["leading"]
    tt, xt = fall["trailing"]
    grid = np.linspace(max(tl[0], tt[0]), min(tl[-1], tt[-1]), 4001)
    return grid, np.interp(grid, tl, xl) - np.interp(grid, tt, xt)


def _first_below(grid, sep, level):
    i = np.nonzero(sep <= level)[0]
    return float(grid[i[0]]) if len(i) else float("nan")


def compare(refs, mine, p):
    """The figures of the comparison (module docstring): RMS of the fall velocities (drafting and long),
    the kiss and overtaking times, the peak fall speeds; each for ours and between the references."""
    d, u_ref = p["d"], sedimentation.u_ref(p)
    U, K = refs["Uhlmann"], refs["Koblitz"]
    out = {}
    for disc in ("leading", "trailing"):
        for tag, t1 in (("drafting", T_DRAFTING), ("long", T_LONG)):
            out[f"rms_{tag}_{disc}"] = rms(mine["fall_velocity"][disc], U["fall_velocity"][disc], 0.0, t1) / u_ref
            out[f"rms_{tag}_{disc}_UK"] = rms(K["fall_velocity"][disc], U["fall_velocity"][disc], 0.0, t1) / u_ref
        upto = lambda c: c[1][c[0] <= T_LONG]  # noqa: E731
        out[f"peak_{disc}"] = float(np.max(upto(mine["fall_velocity"][disc])))
        out[f"peak_{disc}_U"] = float(np.max(upto(U["fall_velocity"][disc])))
        out[f"peak_{disc}_K"] = float(np.max(upto(K["fall_velocity"][disc])))
    for name, src in (("ours", mine), ("U", U), ("K", K)):
        grid, sep = kiss_time(src["fall_position"])
        out[f"t_kiss_{name}"] = _first_below(grid, sep, d)
        out[f"t_overtake_{name}"] = _first_below(grid, sep, 0.0)
    return out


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


def _run(p):
    s = setup(p)
    state, hist = run_setup(s, progress=False, desc=f"DKT d/h = {p['resolution']}")
    t = np.asarray(hist["series"]["t"])
    X = np.asarray(hist["series"]["position"])[:, 1:]
    V = np.asarray(hist["series"]["velocity"])[:, 1:]
    W = np.asarray(hist["series"]["angular_velocity"])[:, 1:]
    return s, state, hist, t, X, V, W


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    r"""Drafting, kissing and tumbling at d/h = 48 to t = 0.4 s against Uhlmann (2005) and Koblitz et al.
    (2017), with d/h = 16, 24 and 32 reported beside it (``quick``: d/h = 12 to t = 0.17 s).

    Checks (full): no overlap (gap :math:`\ge 0` at every step); for each disc the RMS deviation of the
    fall velocity from Uhlmann's over :math:`0 \le t \le 0.15` s within 0.02 :math:`u_\mathrm{ref}`
    (the references' own spread there: 0.06-0.07); the kiss time (fall-direction separation one
    diameter, :func:`kiss_time`) within 5 % of Uhlmann's; each disc's peak fall speed (:math:`t \le 0.3` s)
    inside the band of the two references' peaks widened by 5 %. Reported: the RMS over
    :math:`t \le 0.3` s beside the references' spread, the overtaking time beside Uhlmann's 0.28 s, the
    contact-model kiss (gap below :math:`2\varepsilon_c`) and the tumble (:func:`events`). ``quick``: the
    approach time (gap below d/2) within 0.005 s and the trailing disc's largest fall speed within 11 % of
    the full run's figures over the same time (:data:`QUICK_REF`, :func:`quick_figures`). Draws
    ``<outdir>/dkt.png`` (our curves over both references') and ``dkt-vorticity.png``.
    """
    p = CASE.params(QUICK if quick else FULL)
    s, state, hist, t, X, V, W = _run(p)
    eps_c = p["collision_range"] * s.config.grid.h
    gap, t_kiss_contact, t_tumble = events(t, X, p["d"], eps_c)
    t_app, v_peak = quick_figures(t, X, V, p["d"])
    checks = [Check("no overlap: minimum gap over all steps (cm)", float(gap.min()), 0.0, ">= 0", bool(gap.min() >= 0))]
    row = {"resolution": p["resolution"], "dt": float(s.params.dt), "steps": int(state.step),
           "t_contact": round(t_kiss_contact, 4), "t_tumble": round(t_tumble, 4),
           "min_gap_over_d": round(float(gap.min() / p["d"]), 4), "t_approach": round(t_app, 4),
           "v_peak_trailing": round(v_peak, 3), "wall_time_s": round(hist["wall_time"], 1)}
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
        fig, ax = figure(1, 1, figsize=(6, 4))
        ax.plot(t, -V[:, 1, 1], label="trailing")
        ax.plot(t, -V[:, 0, 1], label="leading")
        ax.set(xlabel="t (s)", ylabel="fall velocity (cm/s)", title=f"DKT quick check, d/h = {p['resolution']}")
        ax.legend(fontsize=8)
        return Validation("dkt", CITATION, checks, save(fig, os.path.join(outdir, "dkt.png")), [row])
    refs = load_references(p)
    mine = ours(t, X, V, W, p)
    c = compare(refs, mine, p)
    rows = [dict(row, **{k: round(v, 4) for k, v in c.items()})]
    for disc in ("leading", "trailing"):
        checks.append(Check(f"{disc} disc: RMS of the fall velocity against Uhlmann over 0 <= t <= {T_DRAFTING:g} s "
                            f"(u_ref; Uhlmann-Koblitz {c[f'rms_drafting_{disc}_UK']:.3f})", c[f"rms_drafting_{disc}"],
                            0.0, f"<= {RMS_DRAFTING_TOL:g}", c[f"rms_drafting_{disc}"] <= RMS_DRAFTING_TOL))
    checks.append(Check("kiss time, fall-direction separation one diameter (s), against Uhlmann",
                        c["t_kiss_ours"], round(c["t_kiss_U"], 4), f"within {KISS_TOL:.0%}",
                        abs(c["t_kiss_ours"] / c["t_kiss_U"] - 1) <= KISS_TOL))
    for disc in ("leading", "trailing"):
        lo = min(c[f"peak_{disc}_U"], c[f"peak_{disc}_K"]) * (1 - PEAK_WIDEN)
        hi = max(c[f"peak_{disc}_U"], c[f"peak_{disc}_K"]) * (1 + PEAK_WIDEN)
        checks.append(Check(f"{disc} disc: peak fall speed up to {T_LONG:g} s (cm/s) in the references' band +- 5 %",
                            c[f"peak_{disc}"], [round(lo, 2), round(hi, 2)], "inside", lo <= c[f"peak_{disc}"] <= hi))
    # refinement: the same at d/h = 16 (reported)
    coarse = []
    for res in REFINEMENT:
        pc = dict(p, resolution=res)
        sc, stc, hc, tc, Xc, Vc, Wc = _run(pc)
        cc = compare(refs, ours(tc, Xc, Vc, Wc, pc), pc)
        rows.append({"resolution": res, "dt": float(sc.params.dt), "steps": int(stc.step),
                     "wall_time_s": round(hc["wall_time"], 1), **{k: round(v, 4) for k, v in cc.items()}})
        coarse.append((res, ours(tc, Xc, Vc, Wc, pc)))
    # the picture: ours over both references
    fig, axes = figure(1, 4, figsize=(24, 4.5))
    panels = (("fall_position", "fall position x (cm, from the top)"), ("fall_velocity", "fall velocity (cm/s)"),
              ("lateral_position", "lateral position y (cm)"), ("angular_velocity", "angular velocity (rad/s)"))
    colors = {"leading": "C0", "trailing": "C3"}
    for ax, (q, label) in zip(axes, panels):
        for disc in ("leading", "trailing"):
            if q in refs["Uhlmann"]:
                ax.plot(*refs["Uhlmann"][q][disc], "k-", lw=1.0, label="Uhlmann 2005" if disc == "leading" else None)
            if q in refs["Koblitz"]:
                ax.plot(*refs["Koblitz"][q][disc], "k--", lw=0.8, label="Koblitz et al. 2017" if disc == "leading" else None)
            ax.plot(*mine[q][disc], color=colors[disc], label=f"jvortex d/h = {p['resolution']}, {disc}")
            for res, m in coarse:
                ax.plot(*m[q][disc], color=colors[disc], ls=":", lw=0.8,
                        label=f"jvortex d/h = {res}" if disc == "leading" else None)
        ax.set(xlabel="t (s)", ylabel=label, xlim=(0, p["t_end"]))
        ax.axvspan(0, T_DRAFTING, color="0.92", zorder=0)
    axes[0].set_title(f"DKT: kiss {c['t_kiss_ours']:.3f} s (Uhlmann {c['t_kiss_U']:.3f})", fontsize=9)
    axes[1].set_title(f"drafting RMS {c['rms_drafting_leading']:.3f} / {c['rms_drafting_trailing']:.3f} u_ref", fontsize=9)
    axes[1].legend(fontsize=7)
    fig_path = save(fig, os.path.join(outdir, "dkt.png"))
    plot_trajectories(s.config.grid, state.omega, hist["series"], bodies_now(s.params, state),
                      os.path.join(outdir, "dkt-vorticity.png"), f"t = {float(state.t):.2f} s", vmax=s.extras["vmax"])
    notes = (f"RMS over 0-{T_LONG:g} s (u_ref): ours {c['rms_long_leading']:.3f} / {c['rms_long_trailing']:.3f} "
             f"(leading / trailing), Uhlmann-Koblitz {c['rms_long_leading_UK']:.3f} / {c['rms_long_trailing_UK']:.3f}; "
             f"overtaking at {c['t_overtake_ours']:.3f} s (Uhlmann {c['t_overtake_U']:.3f}, Koblitz {c['t_overtake_K']:.3f}).")
    return Validation("dkt", CITATION, checks, fig_path, rows, notes=notes)


CASE = Case(
    name="dkt",
    description="drafting, kissing and tumbling of two settling discs (Uhlmann 2005 setup)",
    defaults=DEFAULTS,
    setup=setup,
    validate=validate,
)
