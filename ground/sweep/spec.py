"""Sweep specs: one TOML file names a base scenario and the distributions of what varies.

A value in a spec is either fixed (a number or a string) or a table with exactly one
distribution, drawn once per world:

    n = { int = [3, 10] }                 # integers lo..hi, both included, equally likely
    sigma_m = { uniform = [80.0, 250.0] } # uniform on [lo, hi)
    formation = { choice = ["flat", "stacked"] }

Sections and keys (scripts/sweeps/robustness.toml comments each one):

    [sweep]     base (scenario file, relative to the spec), seed, count
    [uavs]      n, formation, slot_spacing_m, vertical_offset_m, start_altitude_m,
                start_spread_m, start_distance_sigma, start_heading_deg
    [maxima]    n, spacing_sigma, altitude_offset_m, amplitude, sigma_m
    [wind]      speed_fraction_of_V, direction_deg
    [sensor]    model, noise_fraction_of_peak
    [guidance]  holding_radius_m, speed_mps, v_min_over_V, v_max_over_V, L1_over_r_d,
                turn_rate_margin
    [duration]  travel_factor, orbits_per_maximum, forming_orbits, max_s (optional cap)

Refused with the key's name (`SweepSpecError`), as scenario files are.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cloudtrack.errors import SettingError
from ground.sweep.formations import FORMATIONS


class SweepSpecError(SettingError):
    """A sweep spec that cannot be drawn from; `key` is the dotted key at fault."""


@dataclass(frozen=True)
class Fixed:
    value: Any

    def draw(self, rng: np.random.Generator) -> Any:
        return self.value


@dataclass(frozen=True)
class Uniform:
    lo: float
    hi: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.lo, self.hi))


@dataclass(frozen=True)
class Integers:
    lo: int
    hi: int
    """Included."""

    def draw(self, rng: np.random.Generator) -> int:
        return int(rng.integers(self.lo, self.hi + 1))


@dataclass(frozen=True)
class Choice:
    options: tuple[Any, ...]

    def draw(self, rng: np.random.Generator) -> Any:
        return self.options[int(rng.integers(len(self.options)))]


Distribution = Fixed | Uniform | Integers | Choice


@dataclass(frozen=True)
class UavsSpec:
    n: Distribution
    formation: Distribution
    """A name from ground.sweep.formations.FORMATIONS."""
    slot_spacing_m: Distribution
    """Distance between neighbouring slots of the formation."""
    vertical_offset_m: Distribution
    """Altitude offset of the slots of a formation with vertical extent (+- this)."""
    start_altitude_m: Distribution
    """Every UAV starts at this altitude (m above the NED origin)."""
    start_spread_m: Distribution
    """All start positions lie in a disc of this diameter: within this of each other."""
    start_distance_sigma: Distribution
    """The disc's centre lies this many sigma of the first maximum from it."""
    start_heading_deg: Distribution
    """Drawn for each UAV."""


@dataclass(frozen=True)
class MaximaSpec:
    n: Distribution
    """Drawn again while above the number of UAVs (M <= N)."""
    spacing_sigma: Distribution
    """Each maximum after the first lies this many sigma (the larger of the two) from one drawn
    before it, and at least the smallest of this distribution's draws from all others."""
    altitude_offset_m: Distribution
    """Altitude of each maximum relative to the start altitude."""
    amplitude: Distribution
    """A of Eq. (23), per maximum."""
    sigma_m: Distribution
    """sigma of Eq. (23), per maximum."""


@dataclass(frozen=True)
class WindSpec:
    speed_fraction_of_V: Distribution
    direction_deg: Distribution
    """Where the wind blows towards, clockwise from north."""


SENSOR_MODELS = ("gaussian", "counts")
"""Sensor noise models a world can be drawn with (cloudtrack.sensor; worlds._sensor_section
derives each one's [sensor] from the drawn noise fraction)."""


@dataclass(frozen=True)
class SensorSpec:
    model: Distribution
    noise_fraction_of_peak: Distribution
    """Standard deviation of the noise over the highest peak density (A / 2) of the world."""


@dataclass(frozen=True)
class GuidanceSpec:
    holding_radius_m: Distribution
    speed_mps: Distribution
    """V of the leader; every UAV starts at it."""
    v_min_over_V: Distribution
    v_max_over_V: Distribution
    L1_over_r_d: Distribution
    """L1 = this r_d, raised where needed so that 2 V / L1 <= omega_max / turn_rate_margin."""
    turn_rate_margin: Distribution


@dataclass(frozen=True)
class DurationSpec:
    travel_factor: float
    """Flown path over the straight line to the first maximum (forming up and turning in), and
    the least flown path over the straight tour start -> nearest maximum -> nearest next one
    ...; the way to each later maximum is the expanding square's (worlds.py, coverage.py)."""
    orbits_per_maximum: float
    """Holding orbits allowed per maximum beyond mission.converge_time (converging on the circle
    and the orbit the summary measures the holding radius on)."""
    forming_orbits: float
    """Orbits (2 pi r_d / V) allowed once for forming up from the starts."""
    max_s: float | None
    """Cap on the duration (quick looks and tests; capped worlds mostly fall short)."""


@dataclass(frozen=True)
class SweepSpec:
    path: Path
    base: Path
    """The base scenario: every key a spec does not draw comes from it."""
    seed: int
    count: int
    uavs: UavsSpec
    maxima: MaximaSpec
    wind: WindSpec
    sensor: SensorSpec
    guidance: GuidanceSpec
    duration: DurationSpec


_SECTIONS: dict[str, tuple[type, dict[str, Any]]] = {
    "uavs": (UavsSpec, {"slot_spacing_m": 28.284, "vertical_offset_m": 10.0,
                        "start_altitude_m": 100.0, "start_heading_deg": {"uniform": [0.0, 360.0]}}),
    "maxima": (MaximaSpec, {}),
    "wind": (WindSpec, {"direction_deg": {"uniform": [0.0, 360.0]}}),
    "sensor": (SensorSpec, {"model": "gaussian"}),
    "guidance": (GuidanceSpec, {"v_min_over_V": 0.625, "v_max_over_V": 1.5625,
                                "L1_over_r_d": 1.0, "turn_rate_margin": 1.25}),
}


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a sweep spec; raises SweepSpecError with the key."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SweepSpecError(str(path), "no such sweep spec") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepSpecError(str(path), f"not valid TOML: {exc}") from None
    return parse_spec(data, path)


def parse_spec(data: dict[str, Any], path: Path) -> SweepSpec:
    known = {"sweep", "duration", *_SECTIONS}
    for section in data:
        if section not in known:
            raise SweepSpecError(section, f"unknown section (known: {', '.join(sorted(known))})")
    sweep = _table(data, "sweep")
    _refuse_unknown(sweep, "sweep", {"base", "seed", "count"})
    if not isinstance(sweep.get("base"), str):
        raise SweepSpecError("sweep.base", "must name the base scenario file (a string)")
    base = (path.parent / sweep["base"]).resolve()
    if not base.is_file():
        raise SweepSpecError("sweep.base", f"no such scenario file: {base}")
    sections = {}
    for name, (cls, defaults) in _SECTIONS.items():
        table = _table(data, name)
        fields = cls.__dataclass_fields__
        _refuse_unknown(table, name, set(fields))
        values = {}
        for key in fields:
            if key not in table and key not in defaults:
                raise SweepSpecError(f"{name}.{key}", "missing")
            values[key] = distribution(table.get(key, defaults.get(key)), f"{name}.{key}")
        sections[name] = cls(**values)
    model = sections["sensor"].model
    for option in model.options if isinstance(model, Choice) else (model.value,):
        if option not in SENSOR_MODELS:
            raise SweepSpecError("sensor.model", f"{option!r} is not one of {', '.join(SENSOR_MODELS)}")
    shape = sections["uavs"].formation
    for option in shape.options if isinstance(shape, Choice) else (shape.value,):
        if option not in FORMATIONS:
            raise SweepSpecError("uavs.formation", f"{option!r} is not one of {', '.join(FORMATIONS)}")
    duration = _table(data, "duration")
    _refuse_unknown(duration, "duration", set(DurationSpec.__dataclass_fields__))
    return SweepSpec(
        path=path,
        base=base,
        seed=_integer(sweep.get("seed", 1), "sweep.seed", minimum=0),
        count=_integer(sweep.get("count", 1), "sweep.count", minimum=1),
        duration=DurationSpec(
            travel_factor=_positive(duration.get("travel_factor", 1.5), "duration.travel_factor"),
            orbits_per_maximum=_positive(duration.get("orbits_per_maximum", 3.0),
                                         "duration.orbits_per_maximum"),
            forming_orbits=_nonnegative(duration.get("forming_orbits", 1.0),
                                        "duration.forming_orbits"),
            max_s=(None if "max_s" not in duration
                   else _positive(duration["max_s"], "duration.max_s")),
        ),
        **sections,
    )


def distribution(value: Any, key: str) -> Distribution:
    """A spec value as a Distribution: a plain value is Fixed; a table names one law."""
    if not isinstance(value, dict):
        if isinstance(value, (list, tuple)) or value is None:
            raise SweepSpecError(key, f"must be a value or one of {{uniform, int, choice}}, got {value!r}")
        return Fixed(value)
    if len(value) != 1:
        raise SweepSpecError(key, f"must name exactly one of uniform, int, choice; got {sorted(value)}")
    (law, args), = value.items()
    if law == "choice":
        if not isinstance(args, list) or not args:
            raise SweepSpecError(f"{key}.choice", "must be a non-empty list")
        return Choice(tuple(args))
    if law not in ("uniform", "int"):
        raise SweepSpecError(key, f"unknown distribution {law!r} (uniform, int, choice)")
    if not (isinstance(args, list) and len(args) == 2 and all(_is_number(a) for a in args)):
        raise SweepSpecError(f"{key}.{law}", f"must be [lo, hi], got {args!r}")
    lo, hi = args
    if hi < lo:
        raise SweepSpecError(f"{key}.{law}", f"hi = {hi:g} is below lo = {lo:g}")
    if law == "int":
        if not all(isinstance(a, int) for a in args):
            raise SweepSpecError(f"{key}.int", f"must be two integers, got {args!r}")
        return Integers(lo, hi)
    return Uniform(float(lo), float(hi))


def smallest(d: Distribution) -> float:
    """The smallest value `d` can draw (a number)."""
    if isinstance(d, Fixed):
        return float(d.value)
    if isinstance(d, Choice):
        return float(min(d.options))
    return float(d.lo)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _table(data: dict[str, Any], name: str) -> dict[str, Any]:
    t = data.get(name, {})
    if not isinstance(t, dict):
        raise SweepSpecError(name, "must be a table")
    return t


def _refuse_unknown(table: dict[str, Any], section: str, known: set[str]) -> None:
    for k in table:
        if k not in known:
            raise SweepSpecError(f"{section}.{k}", "unknown key")


def _integer(v: Any, key: str, minimum: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise SweepSpecError(key, f"must be an integer >= {minimum}, got {v!r}")
    return v


def _positive(v: Any, key: str) -> float:
    if not _is_number(v) or v <= 0:
        raise SweepSpecError(key, f"must be a number > 0, got {v!r}")
    return float(v)


def _nonnegative(v: Any, key: str) -> float:
    if not _is_number(v) or v < 0:
        raise SweepSpecError(key, f"must be a number >= 0, got {v!r}")
    return float(v)
