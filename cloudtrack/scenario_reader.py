"""Typed look-ups of dotted TOML keys ("uav[2].speed"), each refusing a wrong value with the
key's name: what cloudtrack.scenario reads a scenario file with."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cloudtrack.errors import SettingError


class ScenarioError(SettingError):
    """A scenario that cannot be run; `key` is the dotted TOML key at fault."""


def read_only(a) -> np.ndarray:
    """A float64 array that cannot be written to."""
    a = np.asarray(a, dtype=float)
    a.setflags(write=False)
    return a


class TomlReader:
    """Looks up dotted keys like "uav[2].speed" and checks their type and range."""

    def __init__(self, data: dict[str, Any]):
        self.data = data

    def _get(self, key: str, default: Any = ...) -> Any:
        node: Any = self.data
        for part in key.split("."):
            name, _, idx = part.partition("[")
            if not isinstance(node, dict) or name not in node:
                if default is not ...:
                    return default
                raise ScenarioError(key, "missing")
            node = node[name]
            if idx:
                node = node[int(idx.rstrip("]"))]
        return node

    def number(self, key: str, default: Any = ...) -> float:
        v = self._get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ScenarioError(key, f"must be a finite number, got {v!r}")
        return float(v)

    def positive(self, key: str, default: Any = ...) -> float:
        v = self.number(key, default)
        if v <= 0:
            raise ScenarioError(key, f"must be > 0, got {v:g}")
        return v

    def nonnegative(self, key: str, default: Any = ...) -> float:
        v = self.number(key, default)
        if v < 0:
            raise ScenarioError(key, f"must be >= 0, got {v:g}")
        return v

    def integer(self, key: str) -> int:
        v = self._get(key)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ScenarioError(key, f"must be an integer, got {v!r}")
        return v

    def choice(self, key: str, options: tuple[str, ...], default: Any = ...) -> str:
        v = self._get(key, default)
        if v not in options:
            raise ScenarioError(key, f"must be one of {', '.join(options)}; got {v!r}")
        return v

    def numbers(self, key: str, default: Any = ...) -> list[float]:
        v = self._get(key, default)
        if not isinstance(v, (list, tuple)) or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v
        ):
            raise ScenarioError(key, f"must be a list of numbers, got {v!r}")
        return [float(x) for x in v]

    def vector(self, key: str) -> np.ndarray:
        v = self.numbers(key)
        if len(v) != 3:
            raise ScenarioError(key, f"must be a list of 3 numbers [n, e, d], got {len(v)}")
        return read_only(v)

    def matrix(self, key: str) -> np.ndarray:
        v = self._get(key)
        if not isinstance(v, list) or not v:
            raise ScenarioError(key, "must be a non-empty list of [x, y, z] offsets")
        rows = []
        for i in range(len(v)):
            rows.append(self.vector(f"{key}[{i}]"))
        return read_only(np.vstack(rows))

    def table_list(self, key: str) -> list[dict]:
        v = self._get(key)
        if not isinstance(v, list) or not v or not all(isinstance(t, dict) for t in v):
            raise ScenarioError(key, f"must be one or more [[{key}]] tables")
        return v

    def refuse_unknown(self, known: dict[str, set[str]]) -> None:
        """A misspelt key is an error, not a silently ignored default."""
        for section, body in self.data.items():
            if section not in known:
                raise ScenarioError(section, "unknown section")
            tables = body if isinstance(body, list) else [body]
            for i, t in enumerate(tables):
                if not isinstance(t, dict):
                    raise ScenarioError(section, "must be a table")
                where = f"{section}[{i}]" if isinstance(body, list) else section
                for k in t:
                    if k not in known[section]:
                        raise ScenarioError(f"{where}.{k}", "unknown key")
                if section == "field":
                    for j, mt in enumerate(t.get("maximum", [])):
                        for k in mt:
                            if k not in known["field.maximum"]:
                                raise ScenarioError(f"field.maximum[{j}].{k}", "unknown key")
