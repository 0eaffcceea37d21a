"""Total vorticity and linear impulse of an inviscid Gaussian ring over 500 steps, per free-space reprojection.

    python benchmarks/ring_conservation.py [STEPS] [box|spectral ...]

The issue's conservation check of the vortex ring (float64, inviscid, 500 steps), as the full
``jvortex validate vortex-ring`` runs it (:func:`jvortex.app.cases.vortex_ring.conservation_history`): a/R = 0.2,
a/h = 2, a free-space box 4 cores + 0.2 wide around the ring and its travel, the default 3-D step
(dimension-split, M4', classical stretching, ``poisson_sigma = 1``), dt = 0.01, with ``Config(reprojection=...)``
each way. Prints and writes ``ring-conservation.json`` in the working directory: every 50 steps the node sum of
the vorticity over max|omega| x the box's volume, the impulse's change relative to its start, the largest
vorticity on the box's faces over the initial peak, and the peak. ``docs/figures/ring-conservation.json`` holds
the run of 2026-12-18 (README, "3-D").
"""

import json
import sys

from jvortex.app.cases.vortex_ring import CONSERVATION, conservation_history


def main(n_steps: int, forms):
    runs = []
    for form in forms:
        runs.append(conservation_history(form, n_steps=n_steps))
        for row in runs[-1]["rows"]:
            print(form, row, flush=True)
    with open("ring-conservation.json", "w") as f:
        json.dump({"float": "float64", "runs": runs}, f, indent=1)


if __name__ == "__main__":
    args = sys.argv[1:]
    steps = int(args.pop(0)) if args and args[0].isdigit() else CONSERVATION["n_steps"]
    main(steps, args or ["box", "spectral"])
