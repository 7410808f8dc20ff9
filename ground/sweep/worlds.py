"""Drawing worlds: each one a complete scenario file, from a sweep spec and its base scenario.

World i of a sweep is drawn from its own generator, seeded by (spec seed, i), so it does not
depend on the count nor on the other worlds. Every drawn world is checked by the scenario
reader itself (cloudtrack.scenario.parse_scenario); a world it refuses is drawn again from the
same generator, and the number of such redraws is kept with the world.

What is derived rather than drawn, and why:
- L1 = L1_over_r_d r_d, raised to 2 V turn_rate_margin / omega_max where that is larger (the
  leader's turn rate 2 V / L1 must stay below omega_max, README); L2 = L1 (paper.toml). Where
  this exceeds 2 r_d the scenario check refuses the world and it is redrawn.
- [vehicle] drag_coeff = thrust_accel / v_max^2: full throttle balances drag at v_max, as in
  paper.toml.
- The sensor's noise at the highest peak density P = A / 2 is noise_fraction_of_peak f of it.
  "gaussian": noise_std = f P. "counts" (a pure counter, noise_std = 0): a reading counts
  Poisson(P v) particles in the sample volume v and reports counts / v, of standard deviation
  sqrt(P / v), relative 1 / sqrt(P v); f of the peak is v = 1 / (f^2 P). Both models then read
  the highest peak with the same standard deviation f P (a lower peak P' reads with f P / P'
  relative Gaussian noise, f sqrt(P / P') counting noise). A counter has no noise only with an
  infinite volume: a draw of f = 0 with "counts" is drawn again.
- The duration: the way the mission flies through the maxima (ground.sweep.coverage), at V,
  plus the time to form up (below), plus per maximum mission.converge_time and
  orbits_per_maximum orbits (converging on the circle, then the full orbit after the hand-off
  from which the summary measures the holding radius, and one to spare), capped at max_s,
  rounded up to a whole second. The way: to the nearest maximum straight, times
  travel_factor (the starts lie 0.5-2.5 sigma from it and see its gradient; the factor allows
  for forming up and turning in); to each later one what the searchers fly after the
  hand-off, which does not know where it is: the forced leg, then the expanding square about
  the found patch (tracks S = mission_params.search_spacing_m apart for the group left, legs
  turning clockwise in the wind frame, the leader's turns pi L1 / 4 wide) until it passes
  within the patch's visibility radius (where its density stands 5 readings' noise clear),
  and the way in to the circle; the next one is the one the square passes first. Never less
  than travel_factor times the straight tour from the centre of the starts to the nearest
  maximum, then on to the nearest not yet visited (`tour_m`; the rule before). A square of
  half-side R takes a path of about (2 R)^2 / S, so a patch at Chebyshev distance c from the
  found one (in the square's axes) is passed after about (2 c)^2 / S (0.5-1.6 times that, by
  where on its ring it lies and how far it is seen), (2 c)^2 / (S V) seconds. In seed 1's
  world 2 (S = 217 m, V = 24.9 m/s) this way passed the next patch 30 s and 6 s after the
  searchers first acquired it; the straight tour allowed 1205 s, and the fourth maximum was
  held at 1221 s. In the paper's world (N = 3, a patch 93 m from the starts) forming took
  47 s and the hold came at 110 s: one orbit after it needs 141 s, this rule gives 143 s.
- `maxima_crossed`: the maxima whose holding circle a neighbouring patch crosses
  (ground.sweep.holdable), which the holding law cannot circle on their own; reported, the
  world is not drawn again for it.
- Forming up: the larger of forming_orbits orbits and the way a follower may have to close
  (the starts' diameter plus the formation's largest slot distance) at the speed Eq. (40)
  closes it with: far from its slot the cone pulls with k_a r_a and the velocity feedback
  xi (v - v_d) balances it at k_a r_a / xi faster than the slot moves (2.5 m/s with the
  paper's gains). Worlds of 300 m starts formed up after 85-112 s where one orbit gave
  25-50 s, and were cut short before the hold.
"""

from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import tomli_w

from cloudtrack.scenario import Scenario, ScenarioError, load_scenario, parse_scenario
from cloudtrack.sensor import SensorNoise
from companion.control.frames import WindFrame
from companion.control.params import ControlParams
from ground.sweep.coverage import mission_path, turn_overshoot_m, visibility_radius_m
from ground.sweep.formations import FORMATIONS
from ground.sweep.holdable import crossed_maxima
from ground.sweep.spec import DurationSpec, SweepSpec, SweepSpecError, smallest

MAX_REDRAWS = 200
"""A spec whose worlds the scenario check refuses this many times in a row is an error."""
PLACEMENT_TRIES = 200
"""Tries to place one maximum or one start position before the world is drawn again."""


@dataclass(frozen=True)
class WorldParams:
    """What was drawn for one world, as the table's world columns (units in the names)."""

    world: int
    seed: int
    """run.seed of the world's scenario (its sensor noise)."""
    redraws: int
    """Draws of this world the scenario check refused (or that could not be placed)."""
    n_uav: int
    formation: str
    slot_spacing_m: float
    vertical_offset_m: float
    """0 for a flat formation."""
    n_maxima: int
    maxima_crossed: str
    """Indices of the maxima whose holding circle another patch crosses, ';'-separated ('' for
    none): the holding law circles both patches there, whatever the gradient estimate
    (ground.sweep.holdable)."""
    sigma_min_m: float
    sigma_mean_m: float
    sigma_max_m: float
    amplitude_max: float
    altitude_offset_max_m: float
    """Largest |altitude of a maximum - start altitude|."""
    wind_speed_mps: float
    wind_fraction_of_V: float
    wind_direction_deg: float
    sensor_model: str
    noise_std: float
    """Standard deviation of a reading at the highest peak (the scenario's noise_std for
    "gaussian"; sqrt(P / sample_volume) for "counts")."""
    sample_volume: float
    """"counts": the sample volume derived from the noise (module doc); 0 for "gaussian"."""
    noise_fraction_of_peak: float
    holding_radius_m: float
    speed_mps: float
    v_min_mps: float
    v_max_mps: float
    L1_m: float
    start_spread_m: float
    start_distance_m: float
    """Centre of the starts to the first maximum, horizontal."""
    tour_m: float
    """The straight nearest-neighbour tour from the centre of the starts through every maximum."""
    path_m: float
    """The way the duration allows for (module doc): travel_factor tour_m at least."""
    duration_s: float


@dataclass(frozen=True)
class World:
    params: WorldParams
    toml_text: str
    """The complete scenario file."""


class WorldDrawer:
    """Draws the worlds of one spec (the base scenario read once)."""

    def __init__(self, spec: SweepSpec):
        self.spec = spec
        self.base: Scenario = load_scenario(spec.base)
        self.base_data: dict[str, Any] = tomllib.loads(spec.base.read_text())

    def draw(self, index: int, seed: int | None = None) -> World:
        """World `index` of the sweep seeded `seed` (default: the spec's)."""
        rng = np.random.default_rng([self.spec.seed if seed is None else seed, index])
        last_error: Exception | None = None
        for redraws in range(MAX_REDRAWS):
            try:
                data, params, centre_ned = self._draw_once(rng, index, redraws)
                scenario = parse_scenario(data)
            except (ScenarioError, _Unplaceable) as exc:
                last_error = exc
                continue
            data, params = self._with_duration(data, params, scenario, centre_ned)
            params = replace(params, maxima_crossed=";".join(map(str, crossed_maxima(scenario))))
            header = (f"# World {index} of sweep {self.spec.path.name} (seed "
                      f"{self.spec.seed if seed is None else seed}), drawn by ground.sweep from "
                      f"{self.spec.base.name}.\n")
            header += "".join(f"# {k} = {v}\n" for k, v in asdict(params).items()) + "\n"
            return World(params, header + tomli_w.dumps(data))
        raise SweepSpecError(self.spec.path.name, f"world {index}: {MAX_REDRAWS} draws in a row "
                             f"refused, the last because {last_error}")

    def _draw_once(self, rng: np.random.Generator, index: int,
                   redraws: int) -> tuple[dict, WorldParams, np.ndarray]:
        """The world's scenario (its duration the base's until `_with_duration`), what was
        drawn, and the centre of the starts (NED)."""
        s, base = self.spec, self.base
        n = int(s.uavs.n.draw(rng))
        formation = s.uavs.formation.draw(rng)
        if formation not in FORMATIONS:
            raise SweepSpecError("uavs.formation",
                                 f"{formation!r} is not one of {', '.join(FORMATIONS)}")
        spacing = float(s.uavs.slot_spacing_m.draw(rng))
        vertical = float(s.uavs.vertical_offset_m.draw(rng)) if formation != "flat" else 0.0
        offsets = FORMATIONS[formation](n, spacing, vertical)
        m = self._draw_n_maxima(rng, n)

        start_alt = float(s.uavs.start_altitude_m.draw(rng))
        sigmas = np.array([s.maxima.sigma_m.draw(rng) for _ in range(m)], dtype=float)
        amps = np.array([s.maxima.amplitude.draw(rng) for _ in range(m)], dtype=float)
        alt_off = np.array([s.maxima.altitude_offset_m.draw(rng) for _ in range(m)], dtype=float)
        xy = self._place_maxima(rng, sigmas)
        maxima_ned = np.column_stack([xy, -(start_alt + alt_off)])

        V = float(s.guidance.speed_mps.draw(rng))
        r_d = float(s.guidance.holding_radius_m.draw(rng))
        v_min = V * float(s.guidance.v_min_over_V.draw(rng))
        v_max = V * float(s.guidance.v_max_over_V.draw(rng))
        omega = base.vehicle.omega_max_rps
        L1 = max(float(s.guidance.L1_over_r_d.draw(rng)) * r_d,
                 2.0 * V * float(s.guidance.turn_rate_margin.draw(rng)) / omega)

        spread = float(s.uavs.start_spread_m.draw(rng))
        start_dist = float(s.uavs.start_distance_sigma.draw(rng)) * sigmas[0]
        bearing = rng.uniform(0.0, 2.0 * math.pi)
        centre = xy[0] + start_dist * np.array([math.cos(bearing), math.sin(bearing)])
        starts = self._place_starts(rng, centre, spread / 2.0, n, 2.0 * base.avoidance.r_o)
        headings = [float(s.uavs.start_heading_deg.draw(rng)) % 360.0 for _ in range(n)]

        wind_frac = float(s.wind.speed_fraction_of_V.draw(rng))
        wind_dir = float(s.wind.direction_deg.draw(rng)) % 360.0
        wind = wind_frac * V * np.array([math.cos(math.radians(wind_dir)),
                                         math.sin(math.radians(wind_dir)), 0.0])
        model = s.sensor.model.draw(rng)
        noise_frac = float(s.sensor.noise_fraction_of_peak.draw(rng))
        peak = float(amps.max()) / 2.0
        noise_std = noise_frac * peak
        sensor = _sensor_section(model, noise_frac, peak)
        seed = int(rng.integers(2**31 - 1))

        start_ned = np.column_stack([starts, np.full(n, -start_alt)])
        centre_ned = np.append(centre, -start_alt)

        data = copy.deepcopy(self.base_data)
        data["run"].update(seed=seed)
        data["wind"]["velocity_ned"] = _floats(wind)
        data["field"] = {"maximum": [
            {"position": _floats(p), "amplitude": _r(a), "sigma": _r(sg)}
            for p, a, sg in zip(maxima_ned, amps, sigmas)]}
        data["formation"] = {"offsets": [_floats(o) for o in offsets]}
        data["uav"] = [{"start_position": _floats(p), "start_heading_deg": _r(h), "speed": _r(V)}
                       for p, h in zip(start_ned, headings)]
        data["guidance"].update(holding_radius=_r(r_d), L1=_r(L1), L2=_r(L1), speed=_r(V))
        data["sensor"] = sensor
        data.setdefault("vehicle", {}).update(
            v_min=_r(v_min), v_max=_r(v_max),
            drag_coeff=float(f"{base.vehicle.thrust_accel_mps2 / _r(v_max) ** 2:.6g}"))
        params = WorldParams(
            world=index, seed=seed, redraws=redraws, n_uav=n, formation=formation,
            slot_spacing_m=_r(spacing), vertical_offset_m=_r(vertical), n_maxima=m,
            maxima_crossed="",  # once the scenario is read (draw)
            sigma_min_m=_r(sigmas.min()), sigma_mean_m=_r(sigmas.mean()), sigma_max_m=_r(sigmas.max()),
            amplitude_max=_r(amps.max()), altitude_offset_max_m=_r(np.abs(alt_off).max()),
            wind_speed_mps=_r(wind_frac * V), wind_fraction_of_V=_fraction(wind_frac),
            wind_direction_deg=_r(wind_dir), sensor_model=model, noise_std=_r(noise_std),
            sample_volume=float(sensor.get("sample_volume", 0.0)),
            noise_fraction_of_peak=_fraction(noise_frac), holding_radius_m=_r(r_d), speed_mps=_r(V),
            v_min_mps=_r(v_min), v_max_mps=_r(v_max), L1_m=_r(L1), start_spread_m=_r(spread),
            start_distance_m=_r(start_dist), tour_m=math.nan, path_m=math.nan, duration_s=math.nan,
        )
        return data, params, centre_ned

    def _draw_n_maxima(self, rng: np.random.Generator, n_uav: int) -> int:
        for _ in range(PLACEMENT_TRIES):
            m = int(self.spec.maxima.n.draw(rng))
            if 1 <= m <= n_uav:
                return m
        raise _Unplaceable(f"maxima.n: no draw in 1..{n_uav} (the UAVs drawn)")

    def _place_maxima(self, rng: np.random.Generator, sigmas: np.ndarray) -> np.ndarray:
        """(M, 2) north, east: a random tree, each maximum spacing_sigma from one before it."""
        min_spacing = smallest(self.spec.maxima.spacing_sigma)
        xy = [np.zeros(2)]
        for j in range(1, sigmas.size):
            for _ in range(PLACEMENT_TRIES):
                parent = int(rng.integers(j))
                d = float(self.spec.maxima.spacing_sigma.draw(rng)) * max(sigmas[j], sigmas[parent])
                b = rng.uniform(0.0, 2.0 * math.pi)
                p = xy[parent] + d * np.array([math.cos(b), math.sin(b)])
                if all(np.linalg.norm(p - q) >= min_spacing * max(sigmas[j], sigmas[k]) * (1 - 1e-9)
                       for k, q in enumerate(xy)):
                    xy.append(p)
                    break
            else:
                raise _Unplaceable(f"maximum {j} could not be placed {min_spacing:g} sigma from the others")
        return np.array(xy)

    @staticmethod
    def _place_starts(rng: np.random.Generator, centre: np.ndarray, radius_m: float, n: int,
                      min_apart_m: float) -> np.ndarray:
        """(N, 2) uniform in the disc, at least min_apart_m apart."""
        pts: list[np.ndarray] = []
        for _ in range(PLACEMENT_TRIES * n):
            r, b = radius_m * math.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * math.pi)
            p = centre + r * np.array([math.cos(b), math.sin(b)])
            if all(np.linalg.norm(p - q) >= min_apart_m for q in pts):
                pts.append(p)
                if len(pts) == n:
                    return np.array(pts)
        raise _Unplaceable(f"{n} starts {min_apart_m:g} m apart do not fit in {2 * radius_m:g} m")

    def _with_duration(self, data: dict, params: WorldParams, scenario: Scenario,
                       centre_ned: np.ndarray) -> tuple[dict, WorldParams]:
        """The world with its duration (module doc) and the way it allows for."""
        closing_m = params.start_spread_m + float(
            np.linalg.norm(scenario.formation.offsets_l_m, axis=1).max())
        duration, tour_m, path_m = derive_duration(self.spec.duration, scenario, centre_ned,
                                                   closing_m)
        data["run"]["duration_s"] = duration
        return data, replace(params, tour_m=_r(tour_m), path_m=_r(path_m), duration_s=duration)


def derive_duration(d: DurationSpec, scenario: Scenario, centre_ned: np.ndarray,
                    closing_m: float) -> tuple[float, float, float]:
    """(duration s, straight tour m, path m) of a world (module doc) whose UAVs start about
    `centre_ned` and close up to `closing_m` to form."""
    wind = WindFrame.from_config(scenario.wind)
    maxima, sensor = scenario.field.maxima, SensorNoise.from_config(scenario.sensor)
    maxima_ned = np.array([mx.position_ned_m for mx in maxima], dtype=float)
    ways = mission_path(
        wind.pos_from_ned(centre_ned, 0.0), wind.pos_from_ned(maxima_ned, 0.0),
        np.array([mx.sigma_m for mx in maxima], dtype=float),
        np.array([visibility_radius_m(mx.amplitude, mx.sigma_m, sensor) for mx in maxima]),
        ControlParams.from_scenario(scenario).mission, scenario.n_uav,
        turn_overshoot_m(scenario.guidance.L1_m))
    searched_m = d.travel_factor * ways[0].path_m + sum(w.path_m for w in ways[1:])
    tour_m = _tour_m(centre_ned, maxima_ned)
    path_m = max(d.travel_factor * tour_m, searched_m)
    V, r_d = scenario.guidance.speed_mps, scenario.guidance.holding_radius_m
    orbit_s = 2.0 * math.pi * r_d / V
    t = (path_m / V + forming_s(scenario, closing_m, d.forming_orbits * orbit_s)
         + len(maxima) * (scenario.mission.converge_time_s + d.orbits_per_maximum * orbit_s))
    if d.max_s is not None:
        t = min(t, d.max_s)
    return float(math.ceil(t)), tour_m, path_m


def forming_s(scenario: Scenario, closing_m: float, orbits_s: float) -> float:
    """Time allowed to form up (module doc): the larger of `orbits_s` and `closing_m` at
    Eq. (40)'s closing speed k_a r_a / xi."""
    av = scenario.avoidance
    return max(orbits_s, closing_m * av.xi / (av.k_a * av.r_a))


class _Unplaceable(Exception):
    """A draw whose maxima or starts could not be placed; the world is drawn again."""


def _sensor_section(model: str, noise_fraction: float, peak: float) -> dict[str, Any]:
    """[sensor] for a noise model of spec.SENSOR_MODELS reading the highest peak density `peak`
    with a standard deviation of `noise_fraction` of it (module doc)."""
    if model == "gaussian":
        return {"model": "gaussian", "noise_std": _r(noise_fraction * peak)}
    if model == "counts":
        if noise_fraction <= 0.0:
            raise _Unplaceable("a counter reads without noise only with an infinite sample volume")
        volume = 1.0 / (noise_fraction**2 * peak)
        return {"model": "counts", "noise_std": 0.0, "sample_volume": float(f"{volume:.6g}")}
    raise SweepSpecError("sensor.model", f"{model!r} has no [sensor] section")


def _tour_m(start_ned: np.ndarray, maxima_ned: np.ndarray) -> float:
    """Length of the nearest-neighbour tour from `start_ned` through every maximum."""
    here, left, length = start_ned, list(range(len(maxima_ned))), 0.0
    while left:
        d = [float(np.linalg.norm(maxima_ned[j] - here)) for j in left]
        k = int(np.argmin(d))
        length += d[k]
        here = maxima_ned[left.pop(k)]
    return length


def _r(x: float) -> float:
    """Drawn values as written: to the millimetre (or 1e-3 of their unit)."""
    return round(float(x), 3)


def _fraction(x: float) -> float:
    return round(float(x), 5)


def _floats(v) -> list[float]:
    return [_r(x) for x in v]
