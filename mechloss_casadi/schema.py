"""Typed, validated parameter sections: the one way a component declares its parameters.

A section is a frozen dataclass whose fields are declared with `param`: the TOML key carries the unit
(``bore_mm``), the attribute holds the SI value (``bore`` [m]). Loading checks every key — unknown keys,
missing keys, wrong types, values outside their range — and the error names the full key path, the
value and the allowed range. The same metadata (unit, default, bounds, description, source) is what the
acausal core reads to make a parameter symbolic.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import types
import typing
from collections.abc import Iterator
from typing import Any, ClassVar

from .errors import SpecError
from .units import from_si, slip_hint, split_unit, to_si

_MISSING = dataclasses.MISSING


def param(key: str, default: Any = _MISSING, *, gt: float | None = None, ge: float | None = None,
          lt: float | None = None, le: float | None = None, choices: tuple | None = None,
          plausible: tuple[float, float] | None = None, option: bool = False, unless: str | None = None,
          doc: str = "", source: str = "") -> Any:
    """Declare a section field read from TOML key ``key`` (unit suffix), ``default`` in the key's unit.

    Bounds ``gt/ge/lt/le`` (allowed) and ``plausible = (low, high)`` (real engines, inclusive) are in the
    key's unit. ``default=None`` marks an optional value that the model derives when absent (for example a
    bearing diameter from the Table 4 rule). ``option=True``: the default holds for every engine (a
    modelling choice or law constant), otherwise it is the reference engine's value. ``unless``: another key
    of the section that replaces this one when given (a ring's diametral force for its tangential force).
    """
    if plausible is not None and not plausible[0] < plausible[1]:
        raise ValueError(f"{key}: plausible range {plausible} must be (low, high) with low < high")
    meta = {"key": key, "default": default, "gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices,
            "plausible": plausible, "option": option, "unless": unless, "doc": doc, "source": source}
    return dataclasses.field(metadata=meta)


def key_unit(key: str) -> str | None:
    """Unit suffix of a TOML key (``bore_mm`` -> ``mm``), None for a key without one."""
    try:
        return split_unit(key)[1]
    except SpecError:
        return None


def _base_type(tp):
    """Strip ``X | None`` to ``X``."""
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0] if len(args) == 1 else tp
    return tp


@functools.cache
def _hints(cls) -> dict:
    """The resolved type hints of a section class (cached: resolving them dominates loading a spec)."""
    return typing.get_type_hints(cls)


def _subsection(cls, f: dataclasses.Field):
    """The Section class of field ``f`` of ``cls`` when it is a nested table, else None."""
    tp = _base_type(_hints(cls)[f.name])
    return tp if isinstance(tp, type) and issubclass(tp, Section) else None


def leaf_keys(cls, prefix: str = "") -> Iterator[tuple[str, dict]]:
    """Every value key of section ``cls`` and of its nested tables: (dotted key path, field metadata)."""
    for f in cls.fields():
        path = prefix + f.metadata["key"]
        sub = _subsection(cls, f)
        if sub is None:
            yield path, f.metadata
        else:
            yield from leaf_keys(sub, path + ".")


def overlay(cls, base: dict, own: dict) -> dict:
    """Table ``own`` laid over ``base`` nested table by nested table (``own`` wins key by key).

    A key given in ``own`` also drops the inherited value of the key it replaces (``unless``)."""
    out = dict(base)
    fields = {f.metadata["key"]: f for f in cls.fields()}
    for key, value in own.items():
        f = fields.get(key)
        sub = _subsection(cls, f) if f is not None else None
        if sub is not None and isinstance(value, dict) and isinstance(base.get(key), dict):
            out[key] = overlay(sub, base[key], value)
        else:
            out[key] = value
    for f in cls.fields():
        if f.metadata["unless"] in own and f.metadata["key"] not in own:
            out.pop(f.metadata["key"], None)
    return out


def _join(where: str, key: str) -> str:
    """Dotted key path (``where`` empty at the top level of a file)."""
    return f"{where}.{key}" if where else key


def check_known(cls, table: dict, where: str, nested: bool = True) -> None:
    """Refuse keys the section (and with ``nested`` its nested tables) does not declare; name the closest."""
    fields = {f.metadata["key"]: f for f in cls.fields()}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        close = difflib.get_close_matches(unknown[0], list(fields), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise SpecError(f"[{where or 'top level'}] unknown key(s) {unknown}{hint}; allowed keys: {sorted(fields)}")
    for key, value in table.items():
        sub = _subsection(cls, fields[key])
        if nested and sub is not None and isinstance(value, dict):
            check_known(sub, value, _join(where, key))


def missing_keys(cls, table: dict, prefix: str = "") -> list[str]:
    """Dotted paths of the keys ``table`` must state: those whose default is the reference engine's value
    (not ``option``, not derived when absent) and that no ``unless`` key replaces."""
    missing = []
    for f in cls.fields():
        meta, path = f.metadata, prefix + f.metadata["key"]
        sub = _subsection(cls, f)
        if sub is not None:
            value = table.get(meta["key"], {})
            missing += missing_keys(sub, value if isinstance(value, dict) else {}, path + ".")
        elif (meta["key"] not in table and meta["default"] is not None and not meta["option"]
              and meta["unless"] not in table):
            missing.append(path)
    return missing


class Section:
    """Base of every parameter section. Subclasses are ``@dataclasses.dataclass(frozen=True)``."""

    #: TOML table name of the section (for messages)
    table: ClassVar[str] = ""

    @classmethod
    def fields(cls) -> list[dataclasses.Field]:
        return list(dataclasses.fields(cls))

    @classmethod
    def from_table(cls, table: dict | None, where: str | None = None):
        """Build the section from a TOML table (values in the keys' units); validate everything."""
        where = (cls.table or cls.__name__) if where is None else where
        table = dict(table or {})
        hints = _hints(cls)
        check_known(cls, table, where, nested=False)
        values = {}
        for f in cls.fields():
            meta = f.metadata
            key = meta["key"]
            path = _join(where, key)
            tp = _base_type(hints[f.name])
            if key in table:
                raw = table[key]
            elif meta["default"] is not _MISSING:
                raw = meta["default"]
            else:
                raise SpecError(f"[{where or 'top level'}] missing required key {key!r} ({meta['doc']})")
            if _subsection(cls, f) is not None:
                if raw is not None and not isinstance(raw, dict):
                    raise SpecError(f"{path} must be a table, got {raw!r}")
                values[f.name] = tp.from_table(raw, path)
                continue
            values[f.name] = None if raw is None else _convert(raw, tp, meta, path)
        return cls(**values)

    def to_table(self) -> dict:
        """The section as a TOML-ready table in the keys' units (inverse of `from_table`)."""
        out = {}
        for f in self.fields():
            value = getattr(self, f.name)
            if value is None:
                continue
            if isinstance(value, Section):
                out[f.metadata["key"]] = value.to_table()
                continue
            unit = key_unit(f.metadata["key"])
            out[f.metadata["key"]] = _to_key_unit(value, unit)
        return out

    def replace(self, **changes):
        """A copy with attributes changed (SI values)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def describe(cls) -> list[dict]:
        """One row per key: key, unit, default, bounds, description, source (for docs and reports)."""
        rows = []
        for f in cls.fields():
            m = f.metadata
            rows.append({"key": m["key"], "unit": key_unit(m["key"]) or "-",
                         "default": None if m["default"] is _MISSING else m["default"],
                         "bounds": bounds_text(m), "plausible": plausible_text(m), "option": m["option"],
                         "doc": m["doc"], "source": m["source"]})
        return rows


def _to_key_unit(value, unit: str | None):
    """SI attribute value -> the TOML key's unit (floats and tuples of floats; others unchanged)."""
    if isinstance(value, tuple):
        return [_to_key_unit(v, unit) for v in value]
    if isinstance(value, float) and unit is not None:
        return float(from_si(value, unit))
    return value


def bounds_text(meta: dict) -> str:
    """The allowed range of a key as text (``>= 0, < 0.5``)."""
    parts = []
    for op, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if meta[op] is not None:
            parts.append(f"{sym} {meta[op]:g}")
    if meta["choices"]:
        parts.append("one of " + ", ".join(map(str, meta["choices"])))
    return ", ".join(parts)


def plausible_text(meta: dict) -> str:
    """The plausible range of a key as text (``25–400 mm``, ``-10 to 10 mm``), '' when it has none."""
    if meta["plausible"] is None:
        return ""
    unit, (low, high) = key_unit(meta["key"]), meta["plausible"]
    span = f"{low:g}–{high:g}" if low >= 0 else f"{low:g} to {high:g}"
    return span + (f" {unit}" if unit and unit != "1" else "")


def _check_number(x: float, meta: dict, path: str) -> None:
    if not math.isfinite(x):
        raise SpecError(f"{path} = {x!r}: must be a finite number")
    checks = (("gt", lambda b: x > b), ("ge", lambda b: x >= b),
              ("lt", lambda b: x < b), ("le", lambda b: x <= b))
    for op, ok in checks:
        if meta[op] is not None and not ok(meta[op]):
            hint = slip_hint(x, key_unit(meta["key"]), *meta["plausible"]) if meta["plausible"] else ""
            raise SpecError(f"{path} = {x!r}: must be {bounds_text(meta)}{hint}")
    check_plausible(x, meta, path)


def check_plausible(x: float, meta: dict, path: str) -> None:
    """Refuse ``x`` (in the key's unit) outside the key's plausible range, naming the probable unit slip."""
    if meta.get("plausible") is None:
        return
    low, high = meta["plausible"]
    if not low <= x <= high:
        unit = key_unit(meta["key"])
        shown = f"{x:g} {unit}" if unit and unit != "1" else f"{x:g}"
        what = meta["doc"].split(";")[0].split(" (")[0] or meta["key"]
        raise SpecError(f"{path} = {x:g}: {what} of {shown} is not plausible ({plausible_text(meta)})"
                        f"{slip_hint(x, unit, low, high)}")


def _convert(raw, tp, meta: dict, path: str):
    if meta["choices"] is not None and raw not in meta["choices"]:
        raise SpecError(f"{path} = {raw!r}: must be one of {list(meta['choices'])}")
    if tp is bool:
        if not isinstance(raw, bool):
            raise SpecError(f"{path} = {raw!r}: must be true or false")
        return raw
    if tp is str:
        if not isinstance(raw, str):
            raise SpecError(f"{path} = {raw!r}: must be a string")
        return raw
    if tp is int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise SpecError(f"{path} = {raw!r}: must be an integer")
        _check_number(raw, meta, path)
        return raw
    if tp is float:
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            raise SpecError(f"{path} = {raw!r}: must be a number")
        _check_number(float(raw), meta, path)
        unit = key_unit(meta["key"])
        return float(to_si(float(raw), unit)) if unit else float(raw)
    if typing.get_origin(tp) is tuple:
        (item,) = {a for a in typing.get_args(tp) if a is not Ellipsis}
        if not isinstance(raw, list | tuple) or not raw:
            raise SpecError(f"{path} = {raw!r}: must be a non-empty list")
        sub = dict(meta, choices=None)
        return tuple(_convert(v, item, sub, f"{path}[{i}]") for i, v in enumerate(raw))
    raise TypeError(f"{path}: unsupported field type {tp!r}")  # a programming error, not user input
