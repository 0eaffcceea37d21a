"""Total vorticity and linear impulse of an inviscid Gaussian ring over 500 steps, per free-space step.

    python benchmarks/ring_conservation.py [STEPS] [DT] [conservative|box|spectral ...]

The issue's conservation check of the vortex ring (float64, inviscid, 500 steps), as the full
``jvortex validate vortex-ring`` runs it (:func:`jvortex.app.cases.vortex_ring.conservation_history`): a/R = 0.2,
a/h = 2, a free-space box 4 cores + 0.2 wide around the ring and its travel, ``poisson_sigma = 1``, each mode in
turn: ``conservative``, the conservative step (``Config(conservative=True)``) from the lattice-solenoidal ring;
``box`` and ``spectral``, the default step (dimension-split, M4', classical stretching) with that reprojection,
from the sampled ring. The step is ``CONSERVATION["dt"]`` unless DT is given. Prints and writes
``ring-conservation.json`` in the working directory: every 50 steps the node sum of the vorticity over
max|omega| x the box's volume, the impulse's change relative to its start, the largest vorticity on the box's
faces over the initial peak, and the peak. ``docs/figures/ring-conservation.json`` holds the runs quoted in the
README ("3-D", "Conservation").
"""

import json
import sys

from jvortex.app.cases.vortex_ring import CONSERVATION, CONSERVATION_MODES, conservation_history


def main(n_steps: int, dt: float, modes):
    runs = []
    for mode in modes:
        runs.append(conservation_history(mode, n_steps=n_steps, dt=dt))
        for row in runs[-1]["rows"]:
            print(mode, row, flush=True)
    with open("ring-conservation.json", "w") as f:
        json.dump({"float": "float64", "runs": runs}, f, indent=1)


if __name__ == "__main__":
    args = sys.argv[1:]
    steps = int(args.pop(0)) if args and args[0].isdigit() else CONSERVATION["n_steps"]
    dt = float(args.pop(0)) if args and args[0].replace(".", "", 1).isdigit() else CONSERVATION["dt"]
    modes = args or ["conservative", "box"]
    for m in modes:
        if m not in CONSERVATION_MODES:
            raise SystemExit(f"mode {m!r}: allowed modes are {CONSERVATION_MODES}")
    main(steps, dt, modes)
