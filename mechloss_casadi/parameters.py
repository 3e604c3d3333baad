"""Engine parameters as symbols: the inventory of the spec's leaves and the symbolic copy of a spec.

Every leaf of an `EngineSpec` is addressed by its TOML key path (``piston.top.tangential_force_N``,
``bearings.rod_clearance_ratio_1``). `inventory` lists them all with their SI unit, nominal value, bounds
(from the schema's ``param(...)`` declaration), meaning and source, and whether `EngineLossModel` can make
it a symbol (``freeable``) or why not (``reason``: structural, trace-only, derived, ...). `symbolic_spec`
returns a copy of the spec whose chosen leaves are CasADi expressions: the component builders then build the
same graph with those leaves as inputs. Validation that needs floats runs on the numeric spec (at nominal)
when it is loaded; the symbolic copy bypasses the constructors on purpose.
"""

from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np
import pandas as pd

from .errors import SpecError
from .schema import Section
from .units import split_unit, to_si

#: Sections whose numbers only shape the input traces (synthetic p_cyl, blow-by p_v2/p_v3) or the operating
#: points, never the loss graph of `cycle_losses` (which takes the traces as inputs).
TRACE_ONLY_SECTIONS: dict[str, str] = {
    "combustion": "trace-only: shapes the synthetic cylinder-pressure trace (an input of cycle_losses)",
    "operation": "operating rule: sets the points (speed, load, temperatures, rail pressure), not the model",
}

#: Leaves outside `TRACE_ONLY_SECTIONS` that cannot be symbols, with the reason (key path prefix → reason).
NOT_FREEABLE: dict[str, str] = {
    "lower_heating_value_MJ_per_kg": "output scaling only: enters fuel_share, not the losses",
    "blowby.": "trace-only: the ring-pack labyrinth makes the inter-ring pressure traces",
    "piston.top.end_gap_mm": "trace-only: blow-by path of the inter-ring pressure traces",
    "piston.second.end_gap_mm": "trace-only: blow-by path of the inter-ring pressure traces",
    "piston.oil.end_gap_mm": "trace-only: blow-by path of the inter-ring pressure traces",
    "piston.stribeck.transition_width_1": "numerical regularisation of the Stribeck kink, not a physical constant",
    "piston.stribeck.f_cr": "consistency check only: the model uses B·S_cr^m so both Stribeck branches meet",
    "bearings.eps_max_1": "diagnostic threshold: flags near-contact, does not enter the losses",
    "valvetrain.intake_open_btdc_deg": "hard: valve timing moves the support of the lift law on the grid",
    "valvetrain.intake_close_abdc_deg": "hard: valve timing moves the support of the lift law on the grid",
    "valvetrain.exhaust_open_bbdc_deg": "hard: valve timing moves the support of the lift law on the grid",
    "valvetrain.exhaust_close_atdc_deg": "hard: valve timing moves the support of the lift law on the grid",
    "valvetrain.base_radius_mm": "hard for now: the cam contact geometry is tabulated in numpy at load",
    "valvetrain.intake_max_lift_mm": "hard for now: the lift law is tabulated in numpy at load",
    "valvetrain.exhaust_max_lift_mm": "hard for now: the lift law is tabulated in numpy at load",
    "valvetrain.open_lift_mm": "hard for now: the valve-open weight is tabulated in numpy at load",
    "valvetrain.lift_table_tolerance_pct": "fit tolerance of a lift table: a check, not a model constant",
    "valvetrain.rocker_ratio_1": "hard for now: scales the cam-side lift law tabulated in numpy at load",
    "geometry.compression_ratio": "trace-only: shapes the synthetic cylinder-pressure trace",
    "calibration.": "Eq-65 factors: already the `factors` input of cycle_losses",
}

#: Leaves that cannot be symbols in a roller-follower engine: its contact geometry (pitch curve, curvature,
#: speeds and the roller's angular acceleration) is tabulated in numpy at load [T18 Eqs A.10–A.23].
ROLLER_GEOMETRY: dict[str, str] = {
    key: "hard for now: the roller's contact geometry is tabulated in numpy at load"
    for key in ("valvetrain.roller_radius_mm", "valvetrain.follower_offset_mm")}

#: Freeable leaves that also shape the synthetic cylinder-pressure traces. Derivatives w.r.t. them hold the
#: traces fixed (as with measured traces); a rebuilt model with synthetic traces also moves the traces.
TRACE_SHAPING: frozenset[str] = frozenset({"geometry.bore_mm", "geometry.stroke_mm", "geometry.rod_length_mm",
                                           "geometry.pin_offset_mm"})


def variable_scale(nominal, lower, upper) -> np.ndarray:
    """Scale of each parameter for scaled variables x = θ/scale [SI]: |θ₀|, or a tenth of its range [lower,
    upper] where θ₀ = 0 (of 1 where the range is open)."""
    nominal, span = np.asarray(nominal, float), np.asarray(upper, float) - np.asarray(lower, float)
    return np.where(nominal != 0.0, np.abs(nominal), 0.1 * np.where(np.isfinite(span), span, 1.0))


@dataclass(frozen=True)
class Parameter:
    """One leaf of the spec: TOML key path, units, nominal, bounds and whether it can be a symbol."""

    key: str                  # TOML key path, e.g. "piston.top.tangential_force_N"
    attrs: tuple[str, ...]    # attribute path in the EngineSpec, e.g. ("piston", "top", "tangential_force")
    unit: str                 # unit of the key as written in TOML ("N", "mm", "1", ...)
    nominal: object           # SI value in the spec (float, int, str, bool, tuple or None)
    lower: float | None       # SI bounds from the param(...) declaration (None = unbounded)
    upper: float | None
    doc: str
    source: str
    reason: str = ""          # empty when freeable
    plausible: tuple[float, float] | None = None   # SI range of real engines (schema), None if not declared

    @property
    def search_bounds(self) -> tuple[float, float]:
        """SI bounds for fits and optimisation: the plausible range where declared, else the allowed
        bounds (`allowed`)."""
        return self.plausible if self.plausible is not None else self.allowed

    @property
    def allowed(self) -> tuple[float, float]:
        """The schema's SI bounds of the key (±inf where open)."""
        return (-math.inf if self.lower is None else self.lower, math.inf if self.upper is None else self.upper)

    @property
    def freeable(self) -> bool:
        return not self.reason

    @property
    def si_per_key_unit(self) -> float:
        """d(SI value)/d(value in the key's unit), e.g. 1e-3 for a ``_mm`` key."""
        return float(to_si(1.0, self.unit) - to_si(0.0, self.unit)) if self.unit != "1" else 1.0

    def to_key_unit(self, si_value: float) -> float:
        """SI value → the value as written in TOML."""
        return (si_value - to_si(0.0, self.unit)) / self.si_per_key_unit if self.unit != "1" else si_value

    def from_key_unit(self, value: float) -> float:
        """The value as written in TOML → SI."""
        return _to_si(float(value), self.unit)


def _key_unit(key: str) -> str:
    try:
        unit = split_unit(key)[1]
    except SpecError:
        return "1"
    return unit or "1"


def _to_si(value: float, unit: str) -> float:
    return float(to_si(value, unit)) if unit != "1" else value


def _si_bound(meta: dict, names: tuple[str, str], unit: str) -> float | None:
    values = [meta[n] for n in names if meta.get(n) is not None]
    return _to_si(float(values[0]), unit) if values else None


def _reason(key: str, value, field_type_ok: bool) -> str:
    section = key.split(".", 1)[0]
    if section in TRACE_ONLY_SECTIONS and "." in key:
        return TRACE_ONLY_SECTIONS[section]
    for prefix, why in NOT_FREEABLE.items():
        if key == prefix or (prefix.endswith(".") and key.startswith(prefix)):
            return why
    if value is None:
        return "derived: absent from the spec (a rule fills it); write it in the TOML to free it"
    if not field_type_ok:
        return "structural: " + ("a choice or flag" if isinstance(value, str | bool) else
                                 "an integer count or order" if isinstance(value, int) else "a table of values")
    return ""


def inventory(spec: Section) -> list[Parameter]:
    """Every leaf of ``spec`` (depth first, in declaration order) as a `Parameter`."""
    rows: list[Parameter] = []

    def walk(section: Section, keys: tuple[str, ...], attrs: tuple[str, ...]) -> None:
        for f in section.fields():
            value = getattr(section, f.name)
            meta = f.metadata
            if isinstance(value, Section):
                walk(value, (*keys, meta["key"]), (*attrs, f.name))
                continue
            key = ".".join((*keys, meta["key"]))
            unit = _key_unit(meta["key"])
            is_float = isinstance(value, float) and not isinstance(value, bool)
            plausible = meta.get("plausible")
            rows.append(Parameter(
                key=key, attrs=(*attrs, f.name), unit=unit, nominal=value,
                lower=_si_bound(meta, ("gt", "ge"), unit), upper=_si_bound(meta, ("lt", "le"), unit),
                doc=meta["doc"], source=meta["source"], reason=_reason(key, value, is_float),
                plausible=None if plausible is None else tuple(_to_si(float(v), unit) for v in plausible)))

    walk(spec, (), ())
    if getattr(getattr(spec, "valvetrain", None), "follower", None) == "roller":
        rows = [replace(p, reason=ROLLER_GEOMETRY[p.key]) if p.key in ROLLER_GEOMETRY and p.freeable else p
                for p in rows]
    return rows


def select(spec: Section, free) -> list[Parameter]:
    """The freeable parameters named by ``free`` (TOML key paths), in the given order; clear errors."""
    rows = {p.key: p for p in inventory(spec)}
    chosen = []
    for key in free:
        if key not in rows:
            close = sorted(k for k in rows if k.split(".")[-1] == key.split(".")[-1] or k.startswith(key))
            raise SpecError(f"free parameter {key!r}: no such key in the engine spec"
                            + (f"; did you mean {close[:5]}?" if close else ""))
        if not rows[key].freeable:
            raise SpecError(f"free parameter {key!r} cannot be a symbol: {rows[key].reason}")
        if rows[key] in chosen:
            raise SpecError(f"free parameter {key!r} given twice")
        chosen.append(rows[key])
    return chosen


def with_values(spec: Section, values: dict[tuple[str, ...], object]) -> Section:
    """A copy of ``spec`` with leaves (attribute paths) replaced by ``values`` (SI floats or CasADi
    expressions). Constructors are bypassed: the numeric spec was validated when it was loaded."""

    def replace(section: Section, path: tuple[str, ...], value) -> Section:
        out = copy.copy(section)
        head = path[0]
        object.__setattr__(out, head, value if len(path) == 1 else replace(getattr(section, head), path[1:], value))
        return out

    for path, value in values.items():
        spec = replace(spec, path, value)
    return spec


def symbolic_spec(spec: Section, chosen: list[Parameter], theta: ca.MX) -> Section:
    """``spec`` with the ``chosen`` leaves replaced by the entries of ``theta`` (SI values)."""
    return with_values(spec, {p.attrs: theta[i] for i, p in enumerate(chosen)})


def edited_spec(spec: Section, changes: dict[str, object]) -> Section:
    """A validated copy of ``spec`` with TOML keys set to values in the keys' units (like editing the
    TOML file and loading it again); a value of None removes the key (its default applies)."""
    table = spec.to_table()
    for key, value in changes.items():
        *heads, leaf = key.split(".")
        node = table
        for h in heads:
            node = node.setdefault(h, {})
        if value is None:
            node.pop(leaf, None)
        else:
            node[leaf] = value
    return type(spec).from_table(table, getattr(spec, "name", "engine"))


def assignments(items) -> dict[str, object]:
    """``KEY=VALUE`` strings (a command line's ``--set``) → ``{key: value}``: the value is read as a TOML value
    (``25``, ``1e-4``, ``"SAE 5W-30"``, ``true``), a bare word as a string; units are those of the key."""
    out: dict[str, object] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key, text = key.strip(), text.strip()
        if not sep or not key or not text:
            raise SpecError(f"--set {item!r}: write KEY=VALUE with the TOML key path, e.g. "
                            f"piston.top.tangential_force_N=25")
        if key in out:
            raise SpecError(f"--set {key}: given twice")
        try:
            out[key] = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = text
    return out


def nominal_vector(chosen: list[Parameter]) -> list[float]:
    """SI nominal values of ``chosen`` (finite floats)."""
    values = [float(p.nominal) for p in chosen]
    bad = [p.key for p, v in zip(chosen, values, strict=True) if not math.isfinite(v)]
    if bad:
        raise SpecError(f"free parameters {bad}: nominal values are not finite")
    return values



#: SI unit of each key unit (for the inventory table).
SI_UNITS: dict[str, str] = {
    "mm": "m", "um": "m", "cm": "m", "m": "m", "g": "kg", "kg": "kg", "mg": "kg", "cm3": "m3", "mm2": "m2",
    "deg": "rad", "degCA": "rad", "rad": "rad", "bar": "Pa", "kPa": "Pa", "MPa": "Pa", "GPa": "Pa", "Pa": "Pa",
    "per_GPa": "1/Pa", "N": "N", "kN": "N", "N_per_mm": "N/m", "N_per_m": "N/m", "degC": "K", "K": "K",
    "lpm": "m3/s", "m3_per_s": "m3/s", "lpm_per_rpm": "m3/rad", "per_rpm": "s/rad", "rpm": "rad/s",
    "m_per_s": "m/s", "MJ_per_kg": "J/kg", "cSt": "m2/s", "kg_per_m3": "kg/m3", "pct": "1", "1": "1",
}


#: Reason given for a freeable leaf that has no path to the losses of a particular engine.
INACTIVE = "inactive in this engine: no path to the losses (a mode, follower or option not selected)"


def inventory_table(spec: Section, free=(), inactive=()) -> pd.DataFrame:
    """`inventory` as a table: key, unit (TOML), si_unit, nominal (key unit), nominal_si, lower/upper (SI),
    freeable, free (in this model), reason, doc, source. Keys in ``inactive`` are not freeable here."""
    rows = []
    for p in inventory(spec):
        numeric = isinstance(p.nominal, float)
        reason = INACTIVE if p.key in inactive else p.reason
        rows.append({"key": p.key, "unit": p.unit, "si_unit": SI_UNITS.get(p.unit, p.unit),
                     "nominal": p.to_key_unit(p.nominal) if numeric else p.nominal,
                     "nominal_si": p.nominal if numeric else None,
                     "lower": p.lower, "upper": p.upper,
                     "plausible_low": p.plausible[0] if p.plausible else None,
                     "plausible_high": p.plausible[1] if p.plausible else None,
                     "freeable": not reason, "free": p.key in free,
                     "reason": reason, "shapes_traces": p.key in TRACE_SHAPING, "doc": p.doc, "source": p.source})
    return pd.DataFrame(rows)
