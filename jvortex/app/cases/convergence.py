r"""Spatial convergence of each remeshing kernel (Taylor-Green, periodic).

The relative L2 vorticity error of the Taylor-Green vortex at :math:`t = 1`
(exact: :math:`2\sin x\sin y\,e^{-2\nu t}`) against :math:`h` with
:math:`\Delta t \propto h` (Lagrangian CFL :math:`4/n`), and the slope of a
least-squares fit of :math:`\log e` against :math:`\log h`.
"""

from __future__ import annotations

import os

import numpy as np

from jvortex import solver
from jvortex.app.cases import taylor_green
from jvortex.app.cases.base import Case, Check, Validation, x64
from jvortex.app.plotting import figure, save

CITATION = taylor_green.CITATION + " Kernel orders: Monaghan (1985) for M4'; Cottet et al. (2014), ESAIM: M2AN 48, for Λ4,2 and Λ6,4."

# Required slopes (issue: M4' >= 1.8, Λ4,2 >= 3). Λ6,4 is sixth order in space
# but the second-order RK2 time error (dt ∝ h) caps the observed slope; we ask
# for >= 3. The linear kernel is shown without a requirement.
MIN_SLOPE = {"m4p": 1.8, "lambda42": 3.0, "lambda64": 3.0}
KERNELS = ("linear", "m4p", "lambda42", "lambda64")
NU = 0.01


def errors(kernel, sizes):
    r"""Relative L2 errors :math:`\|\omega - \omega_\mathrm{exact}\|_2/\|\omega_\mathrm{exact}\|_2` of the
    Taylor-Green vortex at :math:`t = 1` (:math:`\nu = 0.01`, :math:`\Delta t \le 4/n`), one per grid
    size ``n`` in ``sizes``, with the remeshing ``kernel``; the exact solution is
    :math:`2\sin x\sin y\,e^{-2\nu t}` (Taylor & Green 1937).
    """
    out = []
    for n in sizes:
        p = taylor_green.CASE.params({"n": n, "nu": NU, "kernel": kernel, "dt": 4.0 / n})
        s = taylor_green.setup(p)
        state, _ = solver.simulate(s.config, s.state, s.params, s.n_steps, save_fields=False)
        ex = taylor_green.exact(s.config.grid, float(state.t), NU)
        out.append(float(np.linalg.norm(np.asarray(state.omega) - ex) / np.linalg.norm(ex)))
    return out


def slope(sizes, errs):
    r"""The observed order of convergence: the least-squares slope p of
    :math:`\log e = p\log h + c` with :math:`h = 2\pi/n` for the ``n`` in ``sizes``.
    """
    h = 2 * np.pi / np.asarray(sizes, float)
    return float(np.polyfit(np.log(h), np.log(errs), 1)[0])


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    """Runs in float64: in float32 the round-off floor (~3e-5 here) hides the Λ6,4 error at 64^2 and beyond."""
    with x64(True):
        return _validate(quick, outdir)


def _validate(quick, outdir):
    sizes = (16, 32, 64) if quick else (16, 32, 64, 128)
    checks, rows = [], []
    fig, ax = figure(figsize=(6, 4.5))
    h = 2 * np.pi / np.asarray(sizes, float)
    for k in KERNELS:
        e = errors(k, sizes)
        sl = slope(sizes, e)
        rows.append({"kernel": k, "sizes": list(sizes), "errors": e, "slope": sl})
        ax.loglog(h, e, "o-", label=f"{k}: slope {sl:.2f}")
        if k in MIN_SLOPE:
            checks.append(Check(f"{k} fitted slope", sl, MIN_SLOPE[k], f">= {MIN_SLOPE[k]}", sl >= MIN_SLOPE[k]))
    for p, ls in ((2, ":"), (4, "--")):
        ax.loglog(h, 0.5 * (h / h[0]) ** p * 0.1, "k" + ls, lw=0.8, label=f"h^{p}")
    ax.set(xlabel="h", ylabel="relative L2 error at t = 1", title="Taylor-Green: convergence per kernel (dt ∝ h, float64)")
    ax.legend(fontsize=8)
    fig_path = save(fig, os.path.join(outdir, "convergence.png"))
    return Validation("convergence", CITATION, checks, fig_path, rows)


def setup(p):
    r"""The Taylor-Green setup at ``p["n"]`` with ``p["kernel"]`` and the convergence study's step
    :math:`\Delta t \le 4/n` (Lagrangian CFL :math:`4/n`, since :math:`\|\nabla u\|_\infty = 1` here).
    """
    return taylor_green.setup(taylor_green.CASE.params({"n": p["n"], "kernel": p["kernel"], "dt": 4.0 / p["n"]}))


CASE = Case(
    name="convergence",
    description="error against h for each kernel (Taylor-Green), fitted slopes",
    defaults={"n": 64, "kernel": "lambda42"},
    setup=setup,
    validate=validate,
)
