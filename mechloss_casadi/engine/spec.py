"""Engine specification: one TOML file (units in the key names) → typed, validated sections.

Each table of the file is the parameter section of one sub-model, declared next to its physics; this
module only composes them. ``load_engine("tormos2018")`` reads a built-in engine from the package's
``data/`` folder, ``load_engine(path)`` a user's file; every error names the key path, the value and the
allowed range.

No value is taken silently from another engine: a file states every key whose default is the reference
engine's value, or says ``extends = "tormos2018"`` (a built-in name or a path relative to the file) and
inherits the keys it leaves out. `load_engine_with_origins` also returns where each key came from.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from ..components.auxiliaries import Auxiliaries
from ..components.bearings import Bearings
from ..components.coolant_pump import CoolantPump
from ..components.fuel_pump import FuelPump
from ..components.oil_pump import OilPump
from ..components.piston import PistonPack
from ..components.valvetrain import ValveTrain
from ..errors import SpecError
from ..files import read_text
from ..lubricant import Lubricant
from ..schema import Section, check_known, key_unit, leaf_keys, missing_keys, overlay, param
from ..toml_text import value_text
from .blowby import BlowBy
from .dynamics import Masses
from .factors import CalibrationFactors
from .kinematics import Geometry
from .operation import Operation
from .pressure import CombustionModel, FullLoad

BUILTIN_ENGINES: tuple[str, ...] = ("tormos2018", "lombardini15ld500", "inline3", "v6")
EXTENDS = "extends"
#: origin of a key that no file states
SCHEMA_DEFAULT, DERIVED = "schema default", "derived (absent)"


def _section(cls: type[Section], doc: str):
    return param(cls.table, {}, doc=doc)


@dataclass(frozen=True)
class EngineSpec(Section):
    """A whole engine: geometry, masses, sub-model parameters, operating rules and calibration factors."""

    table = "engine"

    name: str = param("name", doc="short identifier of the engine")
    description: str = param("description", "", option=True, doc="free text")
    lower_heating_value: float = param("lower_heating_value_MJ_per_kg", 42.5, gt=0.0, plausible=(18.0, 125.0),
                                       doc="fuel lower heating value H_v",
                                       source="EN 590 diesel, Heywood 1988 App. D: 42.5 MJ/kg")
    geometry: Geometry = _section(Geometry, "crank-slider geometry, cylinders, firing order")
    masses: Masses = _section(Masses, "reciprocating and rotating masses")
    piston: PistonPack = _section(PistonPack, "piston rings and skirt")
    blowby: BlowBy = _section(BlowBy, "ring-pack labyrinth (inter-ring pressures)")
    bearings: Bearings = _section(Bearings, "main and connecting-rod bearings")
    valvetrain: ValveTrain = _section(ValveTrain, "cams, followers, springs, valves")
    lubricant: Lubricant = _section(Lubricant, "engine oil")
    combustion: CombustionModel = _section(CombustionModel, "synthetic cylinder-pressure generator")
    coolant_pump: CoolantPump = _section(CoolantPump, "coolant pump and circuit")
    oil_pump: OilPump = _section(OilPump, "oil pump, gallery and relief valve")
    fuel_pump: FuelPump = _section(FuelPump, "high-pressure fuel pump")
    auxiliaries: Auxiliaries = _section(Auxiliaries, "fan, alternator, vacuum, power-steering, A/C (absent: none)")
    operation: Operation = _section(Operation, "operating rules and the engine map")
    full_load: FullLoad = _section(FullLoad, "the engine's full-load curve (load scale, synthetic traces)")
    calibration: CalibrationFactors = _section(CalibrationFactors, "factors of [T18 Eq. 65]")

    @classmethod
    def from_toml(cls, text: str, where: str = "engine", folder: Path | None = None) -> EngineSpec:
        """Parse and validate a complete TOML document (``extends`` resolved relative to ``folder``)."""
        return _spec_with_origins(_parse(text, where), where, folder or Path.cwd())[0]

    def absent_inputs(self) -> dict[str, str]:
        """Operating inputs this engine does not have → why (``T_coolant`` air-cooled, ``p_rail`` no rail)."""
        absent = {}
        if self.coolant_pump.mode == "none":
            absent["T_coolant"] = "the engine has no coolant (coolant_pump.mode = 'none', air-cooled)"
        if not self.fuel_pump.has_rail:
            absent["p_rail"] = f"the engine has no common rail (fuel_pump.mode = {self.fuel_pump.mode!r})"
        return absent

    def with_calibration(self, factors: CalibrationFactors) -> EngineSpec:
        """A copy with other calibration factors."""
        return self.replace(calibration=factors)


def load_engine(name_or_path: str | Path) -> EngineSpec:
    """A built-in engine by name (`BUILTIN_ENGINES`) or an engine TOML file by path."""
    return load_engine_with_origins(name_or_path)[0]


def load_engine_with_origins(name_or_path: str | Path) -> tuple[EngineSpec, dict[str, str]]:
    """The engine and, for every key path (``geometry.bore_mm``), where its value came from: a file name,
    ``extends <engine>`` for an inherited key, `SCHEMA_DEFAULT` or `DERIVED`."""
    table, where, folder = _read_engine(name_or_path)
    return _spec_with_origins(table, where, folder)


def _read_engine(name_or_path: str | Path) -> tuple[dict, str, Path]:
    """(TOML table, name for messages, folder for a relative ``extends``) of a built-in engine or file."""
    name = str(name_or_path)
    if name in BUILTIN_ENGINES:
        text = resources.files("mechloss_casadi").joinpath("data", f"{name}.toml").read_text("utf-8")
        return _parse(text, name), name, Path.cwd()
    path = Path(name_or_path)
    if not path.is_file():
        raise SpecError(f"engine {name!r}: neither a built-in engine {list(BUILTIN_ENGINES)} nor a file")
    return _parse(read_text(path, "engine file", SpecError), path.name), path.name, path.parent


def _parse(text: str, where: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{where}: not valid TOML: {exc}") from None


def _spec_with_origins(table: dict, where: str, folder: Path,
                       chain: tuple[str, ...] = ()) -> tuple[EngineSpec, dict[str, str]]:
    table, origins = _resolve(table, where, folder, chain)
    origins |= {path: SCHEMA_DEFAULT if meta["default"] is not None else DERIVED
                for path, meta in leaf_keys(EngineSpec) if path not in origins}
    try:
        return EngineSpec.from_table(table, ""), origins
    except SpecError as exc:
        raise SpecError(f"{where}: {exc}") from None


def _resolve(table: dict, where: str, folder: Path, chain: tuple[str, ...]) -> tuple[dict, dict[str, str]]:
    """``table`` with its ``extends`` chain laid under it, and the origin of every key it states."""
    table = dict(table)
    base = table.pop(EXTENDS, None)
    own = {path: where for path, _ in leaf_keys(EngineSpec) if _has(table, path)}
    try:
        check_known(EngineSpec, table, "")
    except SpecError as exc:
        raise SpecError(f"{where}: {exc}") from None
    if base is None:
        missing = missing_keys(EngineSpec, table)
        if missing:
            raise SpecError(f"{where}: missing key {missing[0]!r}" + (f" and {len(missing) - 1} more"
                            if len(missing) > 1 else "") + f"; state it, or inherit what is left out with "
                            f'extends = "{BUILTIN_ENGINES[0]}" (a built-in engine or a path)')
        return table, own
    if not isinstance(base, str):
        raise SpecError(f"{where}: extends = {base!r}: must be a built-in engine name or a file path")
    if "name" not in table:
        raise SpecError(f"{where}: missing key 'name': an engine that extends {base!r} needs its own name")
    name = base if base in BUILTIN_ENGINES else str((folder / base).resolve())
    if name in chain:
        raise SpecError(f"{where}: extends = {base!r} makes a loop ({' -> '.join((*chain, name))})")
    base_table, base_where, base_folder = _read_engine(name)
    merged, origins = _resolve(base_table, base_where, base_folder, (*chain, name))
    merged.pop("description", None)     # the base's description does not describe this engine
    inherited = {path: origin if origin.startswith("extends") else f"extends {base_where}"
                 for path, origin in origins.items()}
    merged = overlay(EngineSpec, merged, table)
    return merged, {path: origin for path, origin in (inherited | own).items() if _has(merged, path)}


def _has(table: dict, path: str) -> bool:
    for part in path.split("."):
        if not isinstance(table, dict) or part not in table:
            return False
        table = table[part]
    return True


def key_rows(spec: EngineSpec, origins: dict[str, str]) -> list[dict]:
    """One row per key of ``spec``: key path, value in the key's unit, unit, where the value came from."""
    values = _flatten(spec.to_table())
    return [{"key": path, "value": values.get(path), "unit": key_unit(meta["key"]) or "-",
             "origin": origins.get(path, SCHEMA_DEFAULT)} for path, meta in leaf_keys(EngineSpec)]


def _flatten(table: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in table.items():
        if isinstance(value, dict):
            out |= _flatten(value, f"{prefix}{key}.")
        else:
            out[prefix + key] = value
    return out


def _toml_lines(section: Section, path: str) -> list[str]:
    """``[path]`` table of ``section``: each key with its value and a comment (meaning, source)."""
    lines, nested = [f"[{path}]"] if path else [], []
    docs = {row["key"]: row for row in section.describe()}
    for key, value in section.to_table().items():
        if isinstance(value, dict):
            nested.append(key)
            continue
        row = docs[key]
        note = "; ".join(part for part in (row["doc"], row["source"]) if part)
        lines.append(f"{key} = {value_text(value)}" + (f"  # {note}" if note else ""))
    for key in nested:
        sub = getattr(section, next(f.name for f in section.fields() if f.metadata["key"] == key))
        lines += ["", *_toml_lines(sub, f"{path}.{key}" if path else key)]
    return lines


def spec_to_toml(spec: EngineSpec) -> str:
    """The engine as a TOML document that `load_engine` reads back, every key commented with its source."""
    return "\n".join(_toml_lines(spec, "")) + "\n"
