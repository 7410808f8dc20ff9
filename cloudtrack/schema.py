"""The scenario schema's machinery: a section of a scenario file is a frozen dataclass whose
keyed fields carry their `Key` (TOML name, unit, bounds, default, doc) in the field's metadata,
the way sitl/params.py's `ParamSpec` and PX4's parameter YAML declare a parameter once. From
that one declaration come the checks (on creation, in code as from a file), the reader (which
refuses a missing, misspelt or out-of-range key with its dotted name, "uav[2].speed"), the
known keys and the README's key reference (`reference`).
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, ClassVar

import numpy as np

from cloudtrack.errors import SettingError


class ScenarioError(SettingError):
    """A scenario that cannot be run; `key` is the dotted TOML key at fault."""


def read_only(a) -> np.ndarray:
    """A float64 copy of `a` that cannot be written to."""
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _is_number(v: Any) -> bool:
    return (isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
            and math.isfinite(v))


@dataclass(frozen=True)
class Key:
    """One key of a scenario table: its TOML name, the kind of value, unit, bounds and doc."""

    name: str
    kind: str
    """"number", "integer", "choice", "numbers" (a list), "vector" ([n, e, d]) or "matrix"
    (a non-empty list of vectors)."""
    unit: str
    doc: str
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[str, ...] = ()
    prefixes: tuple[str, ...] = ()
    """"choice": choices that take an argument, written "prefix:ARG" (e.g. "sps30:/dev/ttyUSB0")."""

    def bounds_text(self) -> str:
        """The range as the README shows it: "> 0", "[1, 100]", "(0, 90)", or ""."""
        if self.choices:
            return " | ".join([f'"{c}"' for c in self.choices] + [f'"{p}:ARG"' for p in self.prefixes])
        lo = (f"[{self.ge:g}" if self.ge is not None
              else f"({self.gt:g}" if self.gt is not None else None)
        hi = (f"{self.le:g}]" if self.le is not None
              else f"{self.lt:g})" if self.lt is not None else None)
        if lo and hi:
            return f"{lo}, {hi}"
        if lo:
            return (">= " if lo[0] == "[" else "> ") + lo[1:]
        if hi:
            return ("<= " if hi[-1] == "]" else "< ") + hi[:-1]
        return ""

    def value(self, where: str, v: Any) -> Any:
        """`v` checked against this key and made its type (float, tuple, read-only array);
        raises ScenarioError naming `where` (the dotted key) and why."""
        if self.kind == "number":
            if not _is_number(v):
                raise ScenarioError(where, f"must be a finite number, got {v!r}")
            v = float(v)
            for op, bound, holds in ((">", self.gt, float.__gt__), (">=", self.ge, float.__ge__),
                                     ("<", self.lt, float.__lt__), ("<=", self.le, float.__le__)):
                if bound is not None and not holds(v, float(bound)):
                    raise ScenarioError(where, f"must be {op} {bound:g}, got {v:g}")
            return v
        if self.kind == "integer":
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise ScenarioError(where, f"must be an integer, got {v!r}")
            return int(v)
        if self.kind == "choice":
            prefix, sep, arg = v.partition(":") if isinstance(v, str) else ("", "", "")
            if v not in self.choices and not (sep and arg and prefix in self.prefixes):
                names = list(self.choices) + [f"{p}:ARG" for p in self.prefixes]
                raise ScenarioError(where, f"must be one of {', '.join(names)}; got {v!r}")
            return v
        if self.kind == "numbers":
            if not isinstance(v, (list, tuple, np.ndarray)) or not all(_is_number(x) for x in v):
                raise ScenarioError(where, f"must be a list of numbers, got {v!r}")
            return tuple(float(x) for x in v)
        if self.kind == "vector":
            return _vector(where, v)
        if self.kind == "matrix":
            if not isinstance(v, (list, tuple, np.ndarray)) or len(v) == 0:
                raise ScenarioError(where, "must be a non-empty list of [x, y, z] offsets")
            return read_only(np.vstack([_vector(f"{where}[{i}]", row) for i, row in enumerate(v)]))
        raise AssertionError(f"unknown kind {self.kind!r}")


def _vector(where: str, v: Any) -> np.ndarray:
    if not isinstance(v, (list, tuple, np.ndarray)) or not all(_is_number(x) for x in v):
        raise ScenarioError(where, f"must be a list of numbers, got {v!r}")
    if len(v) != 3:
        raise ScenarioError(where, f"must be a list of 3 numbers [n, e, d], got {len(v)}")
    return read_only(v)


@dataclass(frozen=True)
class Table:
    """A sub-table of a scenario table: `[name]`, or `[[name]]` (one or more) when `many`."""

    cls: type
    many: bool
    doc: str

    @property
    def name(self) -> str:
        return self.cls.TABLE.rpartition(".")[2]


def _key(kind: str, name: str, unit: str, doc: str, default: Any, **kw: Any) -> Any:
    meta = {"key": Key(name, kind, unit, doc, **kw)}
    return field(metadata=meta) if default is MISSING else field(default=default, metadata=meta)


def number(name: str, unit: str, doc: str, default: Any = MISSING, *, gt: float | None = None,
           ge: float | None = None, lt: float | None = None, le: float | None = None) -> Any:
    """A finite number within the given bounds (gt/lt exclusive, ge/le inclusive)."""
    return _key("number", name, unit, doc, default, gt=gt, ge=ge, lt=lt, le=le)


def integer(name: str, doc: str, default: Any = MISSING) -> Any:
    return _key("integer", name, "", doc, default)


def choice(name: str, choices: tuple[str, ...], doc: str, default: Any = MISSING, *,
           prefixes: tuple[str, ...] = ()) -> Any:
    """One of `choices`, or "prefix:ARG" for one of `prefixes` (a non-empty ARG)."""
    return _key("choice", name, "", doc, default, choices=tuple(choices), prefixes=tuple(prefixes))


def numbers(name: str, unit: str, doc: str, default: Any = MISSING) -> Any:
    return _key("numbers", name, unit, doc, default)


def vector(name: str, unit: str, doc: str) -> Any:
    return _key("vector", name, unit, doc, MISSING)


def matrix(name: str, unit: str, doc: str) -> Any:
    return _key("matrix", name, unit, doc, MISSING)


def table(cls: type, doc: str, *, many: bool = False, optional: bool = False,
          absent_none: bool = False) -> Any:
    """A sub-table field; `optional`: a missing table is the section with its defaults;
    `absent_none`: a missing table is None (a table with no meaningful default, [origin])."""
    meta = {"key": Table(cls, many, doc)}
    if absent_none:
        return field(default=None, metadata=meta)
    return field(default_factory=cls, metadata=meta) if optional else field(metadata=meta)


class Section:
    """Base of a scenario table's frozen dataclass: every keyed field is checked and typed on
    creation. `TABLE` is the table's dotted name ("guidance", "field.maximum")."""

    TABLE: ClassVar[str]

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            spec = f.metadata.get("key")
            if isinstance(spec, Key):
                where = f"{self.TABLE}.{spec.name}"
                object.__setattr__(self, f.name, spec.value(where, getattr(self, f.name)))


def key_of(cls: type, field_name: str) -> Key:
    """The Key of a section's field (for messages and for other tables that share its bounds)."""
    return next(f.metadata["key"] for f in fields(cls) if f.name == field_name)


# --------------------------------------------------------------------------- reading


def read_table(cls: type, body: Any, where: str, **extra: Any) -> Any:
    """An instance of `cls` from the TOML table `body` found at `where` ("" for the file
    itself, "uav[1]" for the second [[uav]]); `extra` are fields that are not keys."""
    if not isinstance(body, dict):
        raise ScenarioError(where, "must be a table")
    keyed = [f for f in fields(cls) if "key" in f.metadata]
    names = {f.metadata["key"].name for f in keyed}
    for name in body:
        if name not in names:
            raise ScenarioError(_join(where, name), "unknown key" if where else "unknown section")
    kwargs = dict(extra)
    for f in keyed:
        spec, here = f.metadata["key"], _join(where, f.metadata["key"].name)
        if spec.name not in body:
            if f.default is MISSING and f.default_factory is MISSING:
                if isinstance(spec, Table) and not spec.many:
                    read_table(spec.cls, {}, here)  # names the first key the table lacks
                raise ScenarioError(here, "missing")
            continue
        raw = body[spec.name]
        if isinstance(spec, Table):
            kwargs[f.name] = _read_sub(spec, raw, here)
        else:
            kwargs[f.name] = raw
    try:
        return cls(**kwargs)
    except ScenarioError as exc:
        table_name = getattr(cls, "TABLE", None)
        if table_name and where != table_name and exc.key.startswith(table_name + "."):
            raise ScenarioError(where + exc.key[len(table_name):], exc.why) from None
        raise


def _read_sub(spec: Table, raw: Any, here: str) -> Any:
    if not spec.many:
        return read_table(spec.cls, raw, here)
    if not isinstance(raw, list) or not raw or not all(isinstance(t, dict) for t in raw):
        raise ScenarioError(here, f"must be one or more [[{spec.cls.TABLE}]] tables")
    return tuple(read_table(spec.cls, t, f"{here}[{i}]") for i, t in enumerate(raw))


def _join(where: str, name: str) -> str:
    return f"{where}.{name}" if where else name


# --------------------------------------------------------------------------- the reference


def _default_text(f: Any) -> str:
    if f.default is MISSING:
        return "required"
    d = f.default
    if isinstance(d, str):
        return f'"{d}"'
    if isinstance(d, tuple):
        return "[" + ", ".join(f"{x:g}" for x in d) + "]"
    return f"{d:g}"


def reference_rows(cls: type, where: str = "") -> list[tuple[str, str, str, str, str]]:
    """(key, unit, range, default, meaning) of every key below `cls`, in declaration order."""
    rows = []
    for f in fields(cls):
        spec = f.metadata.get("key")
        if isinstance(spec, Table):
            rows += reference_rows(spec.cls, _join(where, spec.name) + ("[i]" if spec.many else ""))
        elif isinstance(spec, Key):
            rows.append((_join(where, spec.name), spec.unit, spec.bounds_text(), _default_text(f),
                         spec.doc))
    return rows


def reference(cls: type) -> str:
    """The markdown table of every key of the schema rooted at `cls`."""
    lines = ["| key | unit | range | default | meaning |", "| --- | --- | --- | --- | --- |"]
    for key, unit, rng, default, doc in reference_rows(cls):
        cells = (f"`{key}`", unit, rng, default, doc)
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines) + "\n"
