r"""The Taylor-Green vortex at Re 1600 (3-D, periodic :math:`(2\pi)^3`) against a 512^3 DNS.

.. math::  u = \sin x\cos y\cos z, \qquad v = -\cos x\sin y\cos z, \qquad w = 0, \qquad \nu = 1/1600,

so :math:`\omega = (-\cos x\sin y\sin z, -\sin x\cos y\sin z, 2\sin x\sin y\cos z)` and :math:`E(0) = 1/8`
(the mean of :math:`|u|^2/2`). The flow stays laminar to :math:`t \approx 3`, then its vortex sheets roll
up and break down; the dissipation :math:`-dE/dt` peaks at 0.012856 at :math:`t = 8.98` and decays as
the turbulence does.

Reference: the DNS of Dairay, Lamballais, Laizet & Vassilicos (2017), J. Comput. Phys. 337, 252-274
(Incompact3d, 512^3), columns :math:`t`, :math:`E`, :math:`-dE/dt`, :math:`\nu\langle\partial_j u_i
\partial_j u_i\rangle` in ``data/tgv-re1600/dairay2017.csv``. Anchor for a vortex method on this flow: van
Rees, Leonard, Pullin & Koumoutsakos (2011), J. Comput. Phys. 230, 2794-2805.

Ours: :math:`E` from the velocity of every save, :math:`-dE/dt` by central differences of it, and
:math:`\nu\int|\omega|^2/|\Omega|` (equal to :math:`-dE/dt` for a resolved periodic flow; the gap between
the two is the scheme's own dissipation).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jvortex import solver
from jvortex.app.cases.base import Case, Check, Setup, Validation, steps_for
from jvortex.app.plotting import figure, isosurface, q_criterion, save
from jvortex.core.grid import Grid
from jvortex.core.poisson import make_velocity_solver

CITATION = ("Dairay, Lamballais, Laizet & Vassilicos (2017), J. Comput. Phys. 337, 252-274 (DNS, 512^3); "
            "van Rees, Leonard, Pullin & Koumoutsakos (2011), J. Comput. Phys. 230, 2794-2805 (vortex method)")
DATA = Path(__file__).parent / "data" / "tgv-re1600" / "dairay2017.csv"

DEFAULTS = {"n": 64, "nu": 1 / 1600, "kernel": "lambda64", "dt": 0.04, "t_end": 12.0, "save_dt": 0.2}
FULL = {}
# The kernel: Lambda6,4. With Lambda4,2 (the case's kernel to session 4 of issue 15) the 128^3 peak of -dE/dt was
# 6.0 % low (0.01208 at t = 8.8; 4.9 % low at t = 8.6 with half the step), its remesh dissipating the small scales
# the peak is made of; Lambda6,4 at the same step: 0.01281 at t = 8.8 (-0.3 %, -2.0 %).
# The quick variant: 48^3 to t = 3, the laminar phase. Measured (float32, Lambda6,4, dt = 0.05), over
# 1 <= t <= 3 against the DNS: nu int|omega|^2 within 1.28 % with the split step (the 3-D default; Lambda4,2:
# 1.89 %, its tensor RK2 step 1.92 %; checked, 2 %), the energy within 0.07 %. With Lambda4,2: -dE/dt within 6 %
# (the scheme's own dissipation as the sheets form); at 32^3 (tensor) 3.9 %, 0.19 % and 26 % (fails); at 64^3
# nu int|omega|^2 within 1.0 %. The energy alone could not fail: it falls by 1.7 % over the phase.
QUICK = {"n": 48, "dt": 0.05, "t_end": 3.0, "save_dt": 0.1}
QUICK_TOL = 0.02  # on nu int|omega|^2 over the laminar phase (the 2 %)
LAMINAR = (1.0, 3.0)
PEAK_TOL, PEAK_TIME_TOL = 0.05, 0.03  # the goal at 128^3
# The full study: (n, dt) with the Lagrangian CFL about the same. Measured with the split step (the 3-D default) and
# Lambda6,4: 64^3 peak 0.01384 at t = 8.4 (+7.7 %, -6.5 %); 96^3 0.01323 at 8.69 (+2.9 %, -3.2 %); 128^3 0.01281 at
# 8.8 (-0.3 %, -2.0 %: both pass), RMS of -dE/dt over t <= 12 1.5e-3 / 5.4e-4 / 2.2e-4; the study 19 min on 2 cores.
# (Lambda4,2: +8.3 / +5.3 / -6.0 % and -8.7 / -5.5 / -2.0 %, RMS 1.6e-3 / 7.9e-4 / 3.3e-4.)
STUDY = ((64, 0.04), (96, 0.03), (128, 0.025))


def load_reference():
    """``(t, E, -dE/dt, nu <grad u : grad u>)`` of the DNS (:data:`DATA`)."""
    d = np.loadtxt(DATA, delimiter=",", comments="#")
    return d[:, 0], d[:, 1], d[:, 2], d[:, 3]


def initial_vorticity(grid: Grid) -> np.ndarray:
    r"""The Taylor-Green vorticity :math:`(-\cos x\sin y\sin z, -\sin x\cos y\sin z, 2\sin x\sin y\cos z)`."""
    x, y, z = grid.mesh()
    return np.stack([-np.cos(x) * np.sin(y) * np.sin(z), -np.sin(x) * np.cos(y) * np.sin(z),
                     2 * np.sin(x) * np.sin(y) * np.cos(z)])


def setup(p) -> Setup:
    r"""The Taylor-Green vortex on an ``n``-cubed periodic box :math:`[0, 2\pi)^3`, kernel ``kernel``, step ``dt``
    (shortened to end on ``t_end``), saved every ``save_dt``."""
    n = p["n"]
    grid = Grid((n, n, n), 0.0, 2 * math.pi, "periodic")
    config = solver.Config(grid, kernel=p["kernel"])
    omega = jnp.asarray(initial_vorticity(grid), jnp.float32)
    n_steps, save_every, dt = steps_for(p["t_end"], p["dt"], n_saves=int(round(p["t_end"] / p["save_dt"])))
    return Setup(config, solver.init_state(config, omega), solver.make_params(p["nu"], dt, ndim=3), n_steps,
                 save_every, {"vmax": 10.0})


def energy_history(s: Setup, snapshot_t: float | None = None):
    r"""Run ``s``; return ``(t, E, nu<|omega|^2>, state, snapshot)``: the mean kinetic energy and the mean enstrophy
    times :math:`\nu` at every save, from the start, the final state, and ``snapshot``: the state at the save
    nearest ``snapshot_t`` (``None``: the final state). With ``snapshot_t`` the run is made in two pieces, to that
    save and from it to the end."""
    every, n_saves = s.save_every, s.n_steps // s.save_every
    k = n_saves if snapshot_t is None else min(max(1, round(snapshot_t / (float(s.params.dt) * every))), n_saves)
    pieces, state = [], s.state
    for n in (k * every, s.n_steps - k * every):
        if n:
            state, traj = solver.simulate(s.config, state, s.params, n, every, save_fields=False)
            pieces.append(traj)
            if len(pieces) == 1:
                snapshot = state
    final = state
    box = (2 * math.pi) ** 3
    t = np.concatenate([[0.0]] + [np.asarray(p.t) for p in pieces])
    energy = np.concatenate([np.asarray(p.diagnostics["energy"]) for p in pieces])
    enstrophy = np.concatenate([np.asarray(p.diagnostics["enstrophy"]) for p in pieces])
    omega0 = np.asarray(s.state.omega, np.float64)
    velocity = make_velocity_solver(s.config.grid)
    e0 = 0.5 * float(jnp.mean(jnp.sum(velocity(s.state.omega) ** 2, axis=0)))
    E = np.concatenate([[e0], energy / box])
    nu = float(s.params.nu)
    ens = np.concatenate([[nu * float(np.mean(np.sum(omega0**2, axis=0)))], nu * enstrophy / box])
    return t, E, ens, final, snapshot


#: the snapshot drawn by :func:`draw_isosurface` in the full study: near the DNS's dissipation peak (t = 8.98)
SNAPSHOT_T = 9.0
#: the isosurface drawn: Q at this fraction of its largest value
ISO_LEVEL = 0.1


def draw_isosurface(grid: Grid, omega, t: float, path: str) -> str:
    r"""Write a picture of the Q-criterion isosurface :math:`Q = 0.1\max Q` (:data:`ISO_LEVEL`,
    :func:`jvortex.app.plotting.q_criterion` of the velocity of ``omega``) at time ``t``, coloured by
    height :math:`z` (:math:`|\omega|` on it varies at the grid scale across the thin sheets, a speckled picture);
    on an ``n``-cubed grid the surface is marched over every ``n // 64``-th node (128^3: every second one, a
    lighter picture)."""
    w = jnp.asarray(omega, jnp.float32)
    q = q_criterion(grid, make_velocity_solver(grid)(w))
    n = grid.shape[0]
    return isosurface(path, grid, q, ISO_LEVEL * float(q.max()), "z", label="z",
                      step=max(1, n // 64), view=(25.0, -55.0), figsize=(6.0, 5.0),
                      title=f"Taylor–Green, Re 1600: Q = {ISO_LEVEL:g} max Q at t = {t:.3g} ({n}³)")


def _run(p, snapshot_t=None):
    """One run of :func:`setup` with ``p``; ``(t, E, nu<|omega|^2>, -dE/dt, final, setup, snapshot)``."""
    s = setup(p)
    t, E, ens, final, snapshot = energy_history(s, snapshot_t)
    return t, E, ens, -np.gradient(E, t), final, s, snapshot


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    r"""64^3, 96^3 and 128^3 to :math:`t = 12` (:data:`STUDY`; ``quick``: 48^3 to :math:`t = 3`) against the DNS.

    Checks (full): the energy never above its initial value at any size; at the finest size the peak of
    :math:`-dE/dt` within 5 % of the DNS's and its time within 3 % (the issue's goal at 128^3); the coarser
    sizes are reported. Quick: :math:`\nu\int|\omega|^2` within 2 % of the DNS's :math:`-dE/dt` over the laminar
    phase :math:`1 \le t \le 3`. Draws ``<outdir>/taylor-green-3d.png`` and ``taylor-green-3d-isosurface.png``
    (:func:`draw_isosurface` of the finest run at :math:`t \approx 9`, :data:`SNAPSHOT_T`; quick: at its end, t = 3).
    """
    tr, Er, dr, _ = load_reference()
    kr = int(np.argmax(dr))
    runs = [CASE.params(QUICK)] if quick else [CASE.params({"n": n, "dt": dt}) for n, dt in STUDY]
    checks, rows, curves = [], [], []
    for i, p in enumerate(runs):
        last = i == len(runs) - 1
        t, E, ens, dEdt, final, s, snapshot = _run(p, None if quick or not last else SNAPSHOT_T)
        if last:
            draw_isosurface(s.config.grid, snapshot.omega, float(snapshot.t),
                            os.path.join(outdir, "taylor-green-3d-isosurface.png"))
        ref_E, ref_d = np.interp(t, tr, Er), np.interp(t, tr, dr)
        window = (t >= LAMINAR[0]) & (t <= min(LAMINAR[1], t[-1]))
        dev_ens = float(np.max(np.abs(ens[window] / ref_d[window] - 1)))
        row = {"n": p["n"], "dt": float(s.params.dt), "steps": int(s.n_steps), "E_end/E0": float(E[-1] / E[0]),
               "max_E/E0": float(np.max(E) / E[0]), "laminar_dissipation_dev": dev_ens,
               "laminar_energy_dev": float(np.max(np.abs(E[window] / ref_E[window] - 1))),
               "advection": "split" if s.config.split_transport else "tensor"}
        if not quick:
            inner = slice(1, -1)
            k = int(np.argmax(dEdt[inner])) + 1
            row.update(peak=float(dEdt[k]), t_peak=float(t[k]), peak_dev=float(dEdt[k] / dr[kr] - 1),
                       t_peak_dev=float(t[k] / tr[kr] - 1),
                       rms_dEdt=float(np.sqrt(np.mean((dEdt[inner] - ref_d[inner]) ** 2))))
            checks.append(Check(f"{p['n']}^3: energy never above its initial value to t = {t[-1]:g} (max E/E0)",
                                float(np.max(E) / E[0]), 1.0, "<= 1",
                                bool(np.max(E) <= E[0] * (1 + 1e-6)) and not bool(final.failed)))
        rows.append(row)
        curves.append((p["n"], t, E, ens, dEdt))
    if quick:
        dev = rows[0]["laminar_dissipation_dev"]
        checks.append(Check(f"quick ({rows[0]['n']}^3): nu int|omega|^2 against the DNS's -dE/dt over {LAMINAR[0]:g} <= "
                            f"t <= {LAMINAR[1]:g} (max relative deviation)", dev, 0.0, f"<= {QUICK_TOL:g}",
                            dev <= QUICK_TOL))
    else:
        fine = rows[-1]
        checks.append(Check(f"{fine['n']}^3: peak -dE/dt against the DNS's {dr[kr]:.5f}", fine["peak"],
                            round(float(dr[kr]), 6), f"within {PEAK_TOL:.0%}", abs(fine["peak_dev"]) <= PEAK_TOL))
        checks.append(Check(f"{fine['n']}^3: time of the peak against the DNS's {tr[kr]:.2f}", fine["t_peak"],
                            round(float(tr[kr]), 3), f"within {PEAK_TIME_TOL:.0%}",
                            abs(fine["t_peak_dev"]) <= PEAK_TIME_TOL))
    t_end = curves[-1][1][-1]
    fig, axes = figure(1, 2, figsize=(12, 4.5))
    shown = tr <= t_end * (1 + 1e-9)
    axes[0].plot(tr[shown], dr[shown], "k-", lw=1.0, label="DNS 512³ (Dairay et al. 2017)")
    axes[1].plot(tr[shown], Er[shown], "k-", lw=1.0, label="DNS")
    for i, (n, t, E, ens, dEdt) in enumerate(curves):
        axes[0].plot(t[1:-1], dEdt[1:-1], f"C{i}-", label=f"jvortex {n}³, −dE/dt")
        axes[0].plot(t, ens, f"C{i}--", lw=0.8, label=f"jvortex {n}³, ν⟨|ω|²⟩")
        axes[1].plot(t, E, f"C{i}-", label=f"jvortex {n}³")
    axes[0].set(xlabel="t", ylabel="dissipation", xlim=(0, t_end), title="Taylor–Green vortex, Re 1600")
    axes[0].legend(fontsize=7)
    axes[1].set(xlabel="t", ylabel="E", xlim=(0, t_end))
    axes[1].legend(fontsize=8)
    fig_path = save(fig, os.path.join(outdir, "taylor-green-3d.png"))
    return Validation("taylor-green-3d", CITATION, checks, fig_path, rows)


CASE = Case(
    name="taylor-green-3d",
    description="3-D Taylor-Green vortex at Re 1600 against the 512^3 DNS of Dairay et al. (2017)",
    defaults=DEFAULTS,
    setup=setup,
    validate=validate,
)
