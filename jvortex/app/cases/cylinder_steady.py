r"""Steady flow past a circular cylinder at Re = 40: drag and recirculation length.

The cylinder starts impulsively and the flow settles to the steady,
symmetric wake with two attached eddies. Measured at the end of the run:
the drag coefficient (momentum exchange, averaged over the last
``average`` time units) and the recirculation length :math:`L/D`, from the
rear of the cylinder to where the centreline velocity :math:`u_x(x, 0)`
turns positive again.

References (ranges of published values): Tritton (1959) experiments; Dennis
& Chang (1970); Fornberg (1980); Linnick & Fasel (2005, J. Comput. Phys.
206, 157-188: C_D 1.54, L/D 2.28); Taira & Colonius (2007, J. Comput.
Phys. 225, 2118-2137: C_D 1.54, L/D 2.30). The tolerances are the issue's
bands, C_D 1.50-1.60 and L/D 2.10-2.35.
"""

from __future__ import annotations

import os

import jax.numpy as jnp
import numpy as np

from jvortex.app.cases import cylinder
from jvortex.app.cases.base import Case, Check, Validation
from jvortex.app.plotting import figure, plot_vorticity, save
from jvortex.app.runner import run_setup
from jvortex.solver import operators

CITATION = (
    "Linnick & Fasel (2005), J. Comput. Phys. 206, 157-188; Taira & Colonius (2007), J. Comput. Phys. 225, "
    "2118-2137; Dennis & Chang (1970), J. Fluid Mech. 42, 471-489; Tritton (1959), J. Fluid Mech. 6, 547-567."
)
CD_RANGE = (1.50, 1.60)
LD_RANGE = (2.10, 2.35)
# (source, C_D, L/D), as tabulated by Taira & Colonius (2007); drawn for context, the checks use the bands.
PUBLISHED = [("Dennis & Chang 1970", 1.522, 2.345), ("Fornberg 1980", 1.498, 2.24),
             ("Linnick & Fasel 2005", 1.54, 2.28), ("Taira & Colonius 2007", 1.54, 2.30)]
# Domain-size study (D/32, two penalization updates, t = 40-60; the outflow band removes the far wake):
# box end x1 = 9: C_D 1.558, L/D 1.98; x1 = 17: 1.518, 2.09; x1 = 25: 1.506, 2.10. D/48 at x1 = 9 gives
# 1.560, 2.01 (resolution matters less than the wake's truncation).
FULL = {"resolution": 32}
QUICK = {"resolution": 24, "t_end": 20.0, "x1": 6.0}

DEFAULTS = dict(cylinder.DEFAULTS, re=40.0, resolution=32, x0=-3.0, x1=25.0, y0=-3.0, y1=3.0, t_end=60.0,
                damping=16, average=5.0, iterations=2, n_saves=20)


def recirculation_length(config, omega, u_inf=(1.0, 0.0)):
    """``L/D``: from the rear of the cylinder (x = 0.5) to where the centreline velocity
    ``u_x(x, 0)`` turns positive again (linear interpolation in x, and in y between the
    two rows around y = 0 when no row lies on it). Zero when there is no bubble, i.e.
    when ``u_x`` is not negative within two cells of the rear."""
    grid = config.grid
    u = np.asarray(operators(config).velocity(jnp.asarray(omega)))[0] + u_inf[0]
    x, y = grid.axes()
    j = int(np.searchsorted(y, 0.0))  # y[j-1] < 0 <= y[j]
    wy = (0.0 - y[j - 1]) / (y[j] - y[j - 1])
    ux = (1 - wy) * u[:, j - 1] + wy * u[:, j]
    i = int(np.searchsorted(x, 0.5))  # first node behind the rear
    if not np.any(ux[i:i + 3] < 0):
        return 0.0
    while i < len(x) - 1 and ux[i] >= 0:
        i += 1
    while i < len(x) - 1 and ux[i + 1] < 0:
        i += 1
    if i >= len(x) - 1:
        raise ValueError("recirculation_length: the bubble reaches the end of the box; enlarge the box")
    x_zero = x[i] - ux[i] * (x[i + 1] - x[i]) / (ux[i + 1] - ux[i])
    return float(x_zero - 0.5)


def setup(p):
    r"""The cylinder at Re 40 (:func:`jvortex.app.cases.cylinder.setup`): started impulsively in
    :math:`U_\infty = (1, 0)`, run until the wake is steady.
    """
    return cylinder.setup(p)


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    r"""Drag and recirculation length of the steady Re 40 wake (D/32, box :math:`x \le 25`, t = 60).

    :math:`C_D` is the mean momentum-exchange drag over the last ``average`` time units and must lie in
    [1.50, 1.60]; :math:`L/D` (:func:`recirculation_length`) in [2.10, 2.35], the bands covering
    Dennis & Chang (1970), Fornberg (1980), Linnick & Fasel (2005) and Taira & Colonius (2007).
    ``quick`` (D/24, t = 20, :math:`x \le 6`) only checks :math:`C_D` within 25 % of 1.55. Draws
    ``<outdir>/cylinder-steady.png`` and ``cylinder-steady-vorticity.png``.
    """
    p = CASE.params(QUICK if quick else FULL)
    s = setup(p)
    state, hist = run_setup(s, progress=False, desc="cylinder Re 40")
    T, c_pen, _ = cylinder.drag_history(hist["series"], float(s.params.dt), cylinder.initial_impulse(s))
    t = T / 2
    last = t >= t[-1] - p["average"]
    cd = float(np.mean(c_pen[last]))
    drift = float(np.ptp(c_pen[last]))
    ld = recirculation_length(s.config, state.omega)
    checks = [
        Check(f"C_D at t = {t[-1]:.0f} (D/h = {p['resolution']})", cd, list(CD_RANGE),
              f"in [{CD_RANGE[0]}, {CD_RANGE[1]}]", CD_RANGE[0] <= cd <= CD_RANGE[1]),
        Check(f"recirculation length L/D (D/h = {p['resolution']})", ld, list(LD_RANGE),
              f"in [{LD_RANGE[0]}, {LD_RANGE[1]}]", LD_RANGE[0] <= ld <= LD_RANGE[1]),
    ]
    if quick:  # a coarse, short run: the wake is still growing; check that the pipeline gives sane numbers
        checks = [Check("quick: C_D finite and within 25 % of 1.55", cd, 1.55, "within 25 %", abs(cd / 1.55 - 1) < 0.25)]
    rows = [{"resolution": p["resolution"], "t_end": p["t_end"], "dt": float(s.params.dt), "steps": int(state.step),
             "C_D": round(cd, 4), "C_D_spread_last": round(drift, 4), "L_over_D": round(ld, 3),
             "wall_time_s": round(hist["wall_time"], 1)}]
    fig, axes = figure(1, 2, figsize=(13, 4))
    axes[0].plot(t[1:], c_pen[1:], label="jvortex (momentum exchange)")  # step 0: the start's sheet
    axes[0].axhspan(*CD_RANGE, color="0.85", zorder=0, label="tolerance band")
    for name, c, _ in PUBLISHED:
        axes[0].axhline(c, ls=":", lw=0.8)
    axes[0].set(ylim=(1.0, 3.0), xlabel="t U/D", ylabel="C_D", title=f"cylinder Re 40, D/h = {p['resolution']}")
    axes[0].legend()
    axes[1].bar([n for n, _, _ in PUBLISHED] + ["jvortex"], [v for _, _, v in PUBLISHED] + [ld],
                color=["0.6"] * len(PUBLISHED) + ["C0"])
    axes[1].axhspan(*LD_RANGE, color="C1", alpha=0.2, zorder=0, label="tolerance band")
    axes[1].legend(loc="lower right")
    axes[1].set(ylabel="L/D", title="recirculation length")
    axes[1].tick_params(axis="x", labelrotation=20)
    fig_path = save(fig, os.path.join(outdir, "cylinder-steady.png"))
    plot_vorticity(s.config.grid, state.omega, os.path.join(outdir, "cylinder-steady-vorticity.png"),
                   f"Re 40, t = {float(state.t):.0f}", bodies=s.params.bodies, t=float(state.t), vmax=5.0)
    return Validation("cylinder-steady", CITATION, checks, fig_path, rows)


CASE = Case(
    name="cylinder-steady",
    description="steady cylinder wake at Re 40: C_D and recirculation length",
    defaults=DEFAULTS,
    setup=setup,
    validate=validate,
)
