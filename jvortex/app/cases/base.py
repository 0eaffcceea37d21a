"""What a named case is: a setup for ``jvortex run`` and, where a reference
exists, a validation for ``jvortex validate``.

A case is a :class:`Case` with

* ``defaults``: the parameters ``--set key=value`` may override (their types
  are taken from the defaults);
* ``setup(p) -> Setup``: the configuration, initial state, parameters and
  step counts for the parameter dict ``p``;
* ``validate(quick, outdir) -> Validation`` (optional): runs the comparison
  with the case's reference data (stored in the case module, with its
  citation and tolerance), draws ``<outdir>/<case>.png`` and returns the checks.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
from typing import Any, Callable

import jax

__all__ = ["Case", "Setup", "Check", "Validation", "steps_for", "x64"]


@contextlib.contextmanager
def x64(enabled: bool):
    """Run a validation with ``jax_enable_x64`` set to ``enabled``, restoring it afterwards."""
    was = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", enabled)
    try:
        yield
    finally:
        jax.config.update("jax_enable_x64", was)


@dataclasses.dataclass
class Setup:
    """Everything one run needs: ``config`` (static :class:`~jvortex.solver.Config`), the initial
    ``state``, the ``params`` pytree, the number of steps ``n_steps`` and the saving interval
    ``save_every`` (steps per chunk of the runner), and ``extras``: case-specific numbers that the
    runner and the pictures use (e.g. ``u_ref``, ``length`` for force coefficients, ``vmax`` for colours).
    """

    config: Any
    state: Any
    params: Any
    n_steps: int
    save_every: int
    extras: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass
class Check:
    """One compared quantity: ``passed`` is decided by the case's tolerance."""

    name: str
    value: float
    reference: Any
    tolerance: str
    passed: bool

    def to_dict(self):
        v = self.value
        return {
            "name": self.name,
            "value": None if v is None or (isinstance(v, float) and not math.isfinite(v)) else v,
            "reference": self.reference,
            "tolerance": self.tolerance,
            "passed": bool(self.passed),
        }


@dataclasses.dataclass
class Validation:
    """The result of a case's ``validate``: the ``checks`` (:class:`Check`; the validation passes when
    all do), the reference's ``citation``, the path of the drawn ``figure``, the measured numbers as
    ``table`` rows, and free-text ``notes``. ``to_json`` gives what ``jvortex validate --json`` prints.
    """

    case: str
    citation: str
    checks: list
    figure: str | None = None
    table: list | None = None  # rows of measured numbers for the README
    notes: str = ""

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    def to_dict(self):
        return {
            "case": self.case,
            "passed": self.passed,
            "citation": self.citation,
            "checks": [c.to_dict() for c in self.checks],
            "figure": self.figure,
            "table": self.table,
            "notes": self.notes,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, default=float)


@dataclasses.dataclass(frozen=True)
class Case:
    """A named case: its ``name`` and one-line ``description``, the ``defaults`` that
    ``--set key=value`` may override (a value's type is taken from its default), ``setup(p) -> Setup``
    for the parameter dict ``p``, and, where the case has a reference, ``validate(quick, outdir)``.
    ``params(overrides)`` returns the defaults updated by ``overrides`` (strings are coerced to the
    default's type; unknown keys are refused with the allowed ones listed).
    """

    name: str
    description: str
    defaults: dict
    setup: Callable[[dict], Setup]
    validate: Callable[..., Validation] | None = None

    def params(self, overrides: dict | None = None) -> dict:
        p = dict(self.defaults)
        for k, v in (overrides or {}).items():
            if k not in p:
                raise ValueError(f"--set {k}=...: unknown key for case {self.name!r}; allowed keys are {sorted(p)}")
            p[k] = _coerce(self.defaults[k], v, k)
        return p


def _coerce(default, value, key):
    if not isinstance(value, str):
        return value
    try:
        if isinstance(default, bool):
            if value.lower() in ("1", "true", "yes", "on"):
                return True
            if value.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError
        if isinstance(default, int):
            return int(value)
        if isinstance(default, float):
            return float(value)
        if isinstance(default, (tuple, list)):
            return tuple(float(x) for x in value.split(","))
    except ValueError:
        raise ValueError(f"--set {key}={value!r}: expected a value of type {type(default).__name__}") from None
    return value


def steps_for(t_end: float, dt_max: float, n_saves: int = 10):
    """``(n_steps, save_every, dt)``: the fewest steps of at most ``dt_max`` that
    reach ``t_end`` exactly, rounded up to a multiple of ``n_saves`` saves."""
    if not (t_end > 0 and math.isfinite(t_end)):
        raise ValueError(f"t_end={t_end!r}: must be finite and > 0")
    if not (dt_max > 0 and math.isfinite(dt_max)):
        raise ValueError(f"dt_max={dt_max!r}: must be finite and > 0")
    n = max(1, math.ceil(t_end / dt_max - 1e-9))
    save_every = max(1, math.ceil(n / n_saves))
    n = save_every * math.ceil(n / save_every)
    return n, save_every, t_end / n
