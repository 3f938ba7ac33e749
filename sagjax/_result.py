"""The result of one measurement, as data."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

# Status values. "ok" is the only one with a sag number a crew may use.
OK = "ok"
NO_EVIDENCE = "no_evidence"  # no wire between the ends
WEAK_EVIDENCE = "partial_evidence"  # wire found along too little of the curve
AMBIGUOUS = "ambiguous"  # a rival curve fits nearly as well
AT_GRID_EDGE = "at_grid_edge"  # best candidate on the search boundary
TOO_SHORT = "span_too_short"  # the ends are too few pixels apart
UNCERTAIN = "uncertainty_unreliable"  # sampler / linearisation failed its checks
ERROR = "error"  # the record could not be processed at all


@dataclass(frozen=True)
class Measurement:
    """What `sagjax.measure` returns.

    `sag_m` is None unless `status == "ok"`: a photo that does not support an
    answer gets a reason, not a number (the best candidate's sag is kept in
    `diagnostics["candidate_sag_m"]` for research use).
    """

    status: str
    message: str
    method: str
    model: str
    sag_m: float | None
    ends_px: np.ndarray  # (2, 2) ends used by the final curve (refined for "refine")
    ends_px_clicked: np.ndarray  # (2, 2) as given
    curve_px: np.ndarray  # (N, 2) fitted centreline, x/y
    fitness: float
    diagnostics: dict[str, Any] = field(default_factory=dict)
    sag_std_m: float | None = None
    interval_95_m: tuple[float, float] | None = None
    budget: list[dict[str, Any]] | None = None
    uncertainty: dict[str, Any] | None = None
    record: str | None = None
    # Unknown record fields and unusual inputs (see `sagjax._record.LIMITS`),
    # one line each: the measurement ran, but a person should look.
    warnings: tuple[str, ...] = ()
    # Which conductor of a multi-conductor record (its "name" in "conductors").
    conductor: str | None = None
    # Clearance and tension (`sagjax._engineering`): flat keys, see
    # ENGINEERING_KEYS; written as top-level keys by `to_dict`.
    engineering: dict[str, Any] = field(default_factory=lambda: empty_engineering())
    # The estimator's full internal state (maps, stations) for plots and the
    # uncertainty code; not part of the JSON output.
    fit: Any = field(default=None, repr=False, compare=False)

    @property
    def ok(self) -> bool:
        return self.status == OK

    @property
    def clearance_m(self) -> float | None:
        """Lowest conductor point above the ground (None unless ok and asked)."""
        return self.engineering.get("clearance_m")

    @property
    def horizontal_tension_n(self) -> float | None:
        """Horizontal tension m g c (None unless ok and a conductor mass is given)."""
        return self.engineering.get("horizontal_tension_n")

    def to_dict(self, curve_points: int | None = 200) -> dict[str, Any]:
        """JSON-ready dict; `curve_px` is thinned to `curve_points` points."""
        d = {
            f: getattr(self, f)
            for f in self.__dataclass_fields__
            if f not in ("fit", "engineering")
        }
        d.update(empty_engineering() | dict(self.engineering))
        d["diagnostics"] = {k: v for k, v in self.diagnostics.items() if not k.startswith("_")}
        if self.uncertainty is not None:
            d["uncertainty"] = {k: v for k, v in self.uncertainty.items() if not k.startswith("_")}
        curve = np.asarray(self.curve_px)
        if curve_points and len(curve) > curve_points:
            idx = np.unique(np.linspace(0, len(curve) - 1, curve_points).round().astype(int))
            curve = curve[idx]
        d["curve_px"] = curve
        return _jsonable(d)


# The engineering outputs (README, "Clearance and tension"), always present in
# `to_dict()` (None where not asked for, not measured, or not "ok"), so that a
# table of results has the same columns whatever each record asked for.
ENGINEERING_KEYS: tuple[str, ...] = (
    "clearance_m",  # lowest conductor point inside the span above the ground
    "clearance_std_m",
    "clearance_interval_95_m",
    "clearance_at_m",  # horizontal distance of that point from end 1
    "clearance_at_std_m",
    "clearance_at_fraction",  # the same as a share of the span
    "clearance_point_px",  # that point in the photo (OpenCV px)
    "clearance_ground",  # which ground, in words
    "clearance_budget",  # rows {input, estimate, std, sensitivity, contribution_m}
    "clearance_linearity_u",  # the linear interval's check, as the sag's (> 0.1: use mcmc)
    "conductor_type",  # name from the built-in table, if one was named
    "conductor_mass_kg_per_m",
    "tension_model",  # the formula used (and the approximation, for the parabola)
    "horizontal_tension_n",
    "horizontal_tension_std_n",
    "horizontal_tension_interval_95_n",
    "horizontal_tension_budget",  # rows with contribution_n
    "horizontal_tension_linearity_u",
    "support_tension_n",  # [end 1, end 2]
    "support_tension_std_n",
    "support_tension_interval_95_n",  # [[lo, hi] end 1, [lo, hi] end 2]
)


def empty_engineering() -> dict[str, Any]:
    return dict.fromkeys(ENGINEERING_KEYS)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if np.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if hasattr(x, "item") and getattr(x, "shape", None) == ():
        return _jsonable(x.item())
    return x


def end_zone_note(diagnostics: dict) -> str:
    """"; ..." for an ok message whose curve runs beside the wire in an end
    segment (`_conductor.END_ZONE_SEGMENTS`), else ""."""
    ends = diagnostics.get("end_zones") or []
    if not ends:
        return ""
    where = " and ".join(f"end {e}" for e in ends)
    return (
        f"; next to {where} the wire runs beside the curve (over its insulator, a clamp or a "
        "jumper?): check the overlay there"
    )


def default_model(method: str | None) -> str:
    """The curve model a method uses when none is asked for."""
    return "parabola" if method == "paper" else "catenary"


def _without_prefix(message: str, labels) -> str:
    """`message` less a leading "<record path or name>: " (an error line or
    JSON object names the record already)."""
    for label in labels:
        if label and message.startswith(f"{label}: "):
            return message[len(label) + 2 :]
    return message


def error_result(
    message: str,
    method: str | None = "refine",
    model: str | None = None,
    record: str | None = None,
    warnings: tuple[str, ...] = (),
    name: str | None = None,
) -> Measurement:
    """The result object for a record that could not be processed.

    `model` defaults to the method's (catenary for refine, parabola for
    paper), so the JSON says what would have been fitted; a leading
    "<record>: " or "<name>: " is dropped from `message` since the result
    names its record.
    """
    method = method or "refine"
    nan2 = np.full((2, 2), np.nan)
    return Measurement(
        status=ERROR,
        message=_without_prefix(str(message), (record, name)),
        method=method,
        model=model or default_model(method),
        sag_m=None,
        ends_px=nan2,
        ends_px_clicked=nan2,
        curve_px=np.zeros((0, 2)),
        fitness=float("nan"),
        record=record,
        warnings=tuple(warnings),
    )
