r"""Perimeter of an ellipse from its level set: the surface deltas of :mod:`jvortex.bodies.levelset`.

The ellipse :math:`a = 1.5`, :math:`b = 0.75` (perimeter
:math:`7.266336165410756`, Ramanujan/AGM) is placed with a random centre and
orientation on a uniform grid; :math:`\phi` is its **true** signed distance
(:class:`jvortex.bodies.shapes.Ellipse`, :class:`jvortex.bodies.shapes.Transformed`). The
perimeter :math:`h^2\sum_{ij}\delta_{ij}` of each surface delta is compared
with the exact value; the mean relative error over the placements and the
least-squares slope of :math:`\log e` against :math:`\log h` are set side by
side with the table of Cottet's notes (the seed), which compares a
"renormalisation" with Smereka's (2006) delta on the same test.

This is not a flow: ``jvortex run ellipse-perimeter`` is refused; use
``jvortex validate ellipse-perimeter [--quick]``.
"""

from __future__ import annotations

import math
import os

import jax
import jax.numpy as jnp
import numpy as np

from jvortex.app.cases.base import Case, Check, Validation, x64
from jvortex.app.plotting import figure, save
from jvortex.bodies import levelset
from jvortex.bodies.shapes import Ellipse, Transformed
from jvortex.core.grid import Grid

CITATION = (
    "G.-H. Cottet, lecture notes on vortex methods and immersed boundaries (the seed document), table "
    "'Comparison with a recent work of Smereka about approximation of delta-functions: computation of the "
    "arc-length of an ellipse with a = 1.5 and b = 0.75, with random center and orientation'; "
    "P. Smereka, J. Comput. Phys. 211 (2006) 77-90; B. Engquist, A.-K. Tornberg & R. Tsai, "
    "J. Comput. Phys. 207 (2005) 28-51."
)

A, B = 1.5, 0.75
EXACT = 7.266336165410756  # perimeter of the ellipse (a, b) = (1.5, 0.75)
HS = (0.2, 0.1, 0.05, 0.025, 0.0125, 0.00625)
QUICK_HS = (0.2, 0.1, 0.05, 0.025)
PLACEMENTS, QUICK_PLACEMENTS = 10, 5
RNG_SEED = 20060301
CENTRE = 0.25  # random centre in [-CENTRE, CENTRE]^2
HALF = 2.8  # the grid [-HALF, HALF)^2 holds every kernel's support at every h (2.8 / 0.2 is an integer)

# The seed's table: h -> (Smereka's delta, "renormalisation"), mean relative errors.
SEED = {
    0.2: (9.38e-3, 1.5e-1),
    0.1: (2.23e-3, 5e-3),
    0.05: (8.12e-4, 1.3e-3),
    0.025: (2.71e-4, 3e-4),
    0.0125: (7.58e-5, 8e-5),
    0.00625: (3.04e-5, 2e-5),
}
SEED_ORDERS = {"smereka": (None, 2.07, 1.46, 1.58, 1.83, 1.32), "renormalization": (None, None, 1.9, 2.11, 1.9, 2)}

# The surface deltas compared: label -> (levelset.perimeter method, options).
METHODS = {
    "smereka": ("smereka", {}),
    "regularized": ("regularized", {}),
    "renormalized": ("renormalized", {"kernel": "bspline3", "order": 2}),
    "renormalized-b5": ("renormalized", {"kernel": "bspline5", "order": 4}),
    "renormalized-b5c": ("renormalized", {"kernel": "bspline5c", "order": 4}),
}
LABELS = {
    "smereka": "Smereka (2006), first order",
    "regularized": "regularized cosine, eps = 1.5h",
    "renormalized": "renormalized, cubic B-spline",
    "renormalized-b5": "renormalized, quintic B-spline, 4th-order grad",
    "renormalized-b5c": "renormalized, corrected quintic (3-D kernel), 4th-order grad",
}
BEST = "renormalized-b5"

# Tolerances (the goal): at every h <= 0.1 the best method's mean
# relative error is at most the smaller of the seed's two columns, and its
# fitted order over h <= 0.1 is at least 2. Our Smereka delta reimplements the
# seed's Smereka column: within a factor 3 of it at every h.
CHECK_HMAX = 0.1
MIN_ORDER = 2.0
SMEREKA_FACTOR = 3.0


def placements(n, seed=RNG_SEED):
    """``n`` random (centre, angle) pairs, fixed by ``seed``."""
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-CENTRE, CENTRE, 2), float(rng.uniform(0, math.pi))) for _ in range(n)]


def _grid(h):
    n = int(round(2 * HALF / h))
    return Grid((n, n), -HALF, HALF, "unbounded")


def relative_errors(h, places):
    """``{label: array of |P_h / P - 1| per placement}`` at grid spacing ``h``."""
    grid = _grid(h)
    pts = jnp.stack([jnp.asarray(x) for x in grid.mesh()], axis=-1)

    @jax.jit
    def perimeters(offset, angle):
        phi = Transformed(Ellipse(A, B), offset, angle)(pts)
        return jnp.stack([levelset.perimeter(phi, grid.h, m, **o) for m, o in METHODS.values()])

    out = np.array([np.asarray(perimeters(jnp.asarray(c), jnp.asarray(t))) for c, t in places])
    return {label: np.abs(out[:, k] / EXACT - 1) for k, label in enumerate(METHODS)}


def fitted_order(hs, errs):
    """Least-squares slope of ``log err`` against ``log h``."""
    return float(np.polyfit(np.log(hs), np.log(errs), 1)[0])


def validate(quick: bool = False, outdir: str = "validation") -> Validation:
    r"""Mean relative perimeter error :math:`|h^2\sum_{ij}\delta_{ij}/P - 1|` of each surface delta of
    :mod:`jvortex.bodies.levelset` for the ellipse a = 1.5, b = 0.75 (:math:`P = 7.266336\ldots`) over random
    placements, at h = 0.2 ... 0.00625 (``quick``: to 0.025, 5 placements), in float64.

    Checks: at every :math:`h \le 0.1` the renormalised quintic delta is at most the smaller of the
    seed table's Smereka and renormalisation errors, its fitted order is at least 2, and our
    Smereka (2006) delta is within a factor 3 of the seed's Smereka column at every h. Draws
    ``<outdir>/ellipse-perimeter.png``.
    """
    hs = QUICK_HS if quick else HS
    places = placements(QUICK_PLACEMENTS if quick else PLACEMENTS)
    with x64(True):
        errs = {label: [] for label in METHODS}
        for h in hs:
            e = relative_errors(h, places)
            for label in METHODS:
                errs[label].append(float(np.mean(e[label])))
    fit = [k for k, h in enumerate(hs) if h <= CHECK_HMAX + 1e-12]
    orders = {label: fitted_order([hs[k] for k in fit], [v[k] for k in fit]) for label, v in errs.items()}
    seed_orders = {
        name: fitted_order([hs[k] for k in fit], [SEED[hs[k]][j] for k in fit])
        for j, name in enumerate(("smereka", "renormalization"))
    }

    checks = []
    for k in fit:
        h, e = hs[k], errs[BEST][k]
        ref = min(SEED[h])
        checks.append(Check(f"{BEST}: mean rel. perimeter error at h={h:g}", e, ref,
                            f"<= min(seed Smereka, seed renormalisation) = {ref:g}", e <= ref))
    checks.append(Check(f"{BEST}: fitted order over h <= {CHECK_HMAX:g}", orders[BEST], MIN_ORDER,
                        f">= {MIN_ORDER:g}", orders[BEST] >= MIN_ORDER))
    ratios = [errs["smereka"][k] / SEED[h][0] for k, h in enumerate(hs)]
    worst = float(max(max(r, 1 / r) for r in ratios))
    checks.append(Check("smereka: worst ratio to the seed's Smereka column (either way)", worst, 1.0,
                        f"<= {SMEREKA_FACTOR:g}", worst <= SMEREKA_FACTOR))

    rows = []
    for k, h in enumerate(hs):
        row = {"h": h}
        row.update({label: errs[label][k] for label in METHODS})
        row["seed_smereka"], row["seed_renormalization"] = SEED[h]
        rows.append(row)

    fig, ax = figure(figsize=(6.5, 5))
    marks = {"smereka": "o", "regularized": "v", "renormalized": "s", "renormalized-b5": "D", "renormalized-b5c": "^"}
    for label in METHODS:
        ax.loglog(hs, errs[label], marks[label] + "-", label=f"{LABELS[label]} (order {orders[label]:.2f})")
    sh = sorted(SEED)
    ax.loglog(sh, [SEED[h][0] for h in sh], "o--", mfc="none", color="k", label="seed: Smereka")
    ax.loglog(sh, [SEED[h][1] for h in sh], "s--", mfc="none", color="gray", label="seed: renormalisation")
    hh = np.array([min(hs), CHECK_HMAX])
    ax.loglog(hh, SEED[CHECK_HMAX][0] * (hh / CHECK_HMAX) ** 2, "k:", lw=1, label="h^2")
    ax.set(xlabel="h", ylabel="mean relative perimeter error",
           title=f"ellipse a={A}, b={B}: {len(places)} random placements")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig_path = save(fig, os.path.join(outdir, "ellipse-perimeter.png"))
    notes = ("fitted orders over h <= 0.1: " + ", ".join(f"{k} {v:.2f}" for k, v in orders.items())
             + f"; seed: Smereka {seed_orders['smereka']:.2f}, renormalisation {seed_orders['renormalization']:.2f}. "
             "'renormalized' is our reading of the seed's renormalisation (ETT width rescaling, B-spline kernel).")
    return Validation("ellipse-perimeter", CITATION, checks, fig_path, rows, notes)


def setup(p):
    """Refused: this case tests the level-set surface deltas and has no flow to run.

    Raises:
      ValueError: always; use ``jvortex validate ellipse-perimeter``.
    """
    raise ValueError("case 'ellipse-perimeter' tests the level-set surface deltas, it is not a flow; "
                     "use `jvortex validate ellipse-perimeter`")


CASE = Case(
    name="ellipse-perimeter",
    description="ellipse perimeter by level-set surface deltas vs Smereka (2006) and Cottet's table",
    defaults={},
    setup=setup,
    validate=validate,
)
