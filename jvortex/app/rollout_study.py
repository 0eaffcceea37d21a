r"""The long-horizon gradient study on the coarse Re 100 cylinder wake (README, *Long horizons*).

``python -m jvortex.app.rollout_study --full`` (D/16) or ``--quick`` (D/8) runs
:func:`jvortex.workflows.rollout.gradient_growth` on the ``cylinder-wake`` case and prints (or writes
with ``--json``) how :math:`\partial\bar C_D/\partial U` and :math:`\partial\bar C_D/\partial\nu`
grow with the horizon.
"""

from __future__ import annotations

import argparse
import json
import math

from jvortex.workflows.rollout import gradient_growth

__all__ = ["wake_setup", "main"]


def wake_setup(resolution: int = 16, x1: float = 8.0, y: float = 4.0, damping: int = 16):
    """The Re 100 cylinder wake of :mod:`jvortex.app.cases.cylinder_wake` on a coarse grid (``resolution`` per D)."""
    from jvortex.app.cases import cylinder_wake

    p = cylinder_wake.CASE.params({"resolution": resolution, "x1": x1, "y0": -y, "y1": y, "damping": damping,
                                   "smoothing": 1.0, "t_end": 1.0, "n_saves": 1})
    return cylinder_wake.setup(p)



def main(argv=None):
    """The command line of the study (``--quick`` / ``--full``, ``--json``, ``--reverse``)."""
    ap = argparse.ArgumentParser(description="Gradient growth with the horizon on the coarse Re 100 cylinder wake")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true",
                   help="D/8 on [-3, 6] x [-3, 3], 2,000 steps (t = 250; minutes on 2 cores)")
    g.add_argument("--full", action="store_true", help="D/16 on [-3, 8] x [-4, 4], 2,000 steps (t = 125; default)")
    ap.add_argument("--json", help="write the result here")
    ap.add_argument("--reverse", type=int, default=None, help="also one reverse-mode gradient at this horizon")
    a = ap.parse_args(argv)
    if a.quick:
        s = wake_setup(8, x1=6.0, y=3.0, damping=8)
    else:
        s = wake_setup(16)
    n, hz = 2000, (100, 200, 500, 1000, 2000)
    period = 1 / 0.165 / float(s.params.dt)  # steps per shedding period
    out = gradient_growth(s, n, hz, truncate=_divisor_near(n, period), reverse_check=a.reverse)
    out["grid"] = list(s.config.grid.shape)
    out["resolution"] = 8 if a.quick else 16
    text = json.dumps(out, indent=1)
    if a.json:
        with open(a.json, "w") as fh:
            fh.write(text)
    print(text)


def _divisor_near(n, target):
    return min((d for d in range(1, n + 1) if n % d == 0), key=lambda d: abs(math.log(d / target)))


if __name__ == "__main__":
    main()
