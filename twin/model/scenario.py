"""The scenario: every physical and problem parameter in one frozen, typed object.

Defaults are the seed paper's Table I (Wang et al., ICC 2023); every parameter the paper
leaves open is documented, with its source, in ``docs/scenario.md``.

A scenario is a tree of frozen dataclasses, one per section.  It loads from TOML or JSON
where every section and every field is optional over the defaults::

    [fleet]
    n_uavs = 15
    [airframe]
    profile_drag = false

Unknown keys, wrong types and out-of-range values raise :class:`ScenarioError` with one line
that names the field (``airframe.v_up``) and what it accepts.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uav_twin.twin.model.errors import ScenarioError
from uav_twin.twin.model.io import atomic_write_text


def _f(
    default: Any,
    unit: str = "",
    doc: str = "",
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
) -> Any:
    """A scenario field with its unit, one-line doc and valid range."""
    meta = {"unit": unit, "doc": doc, "lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open}
    if isinstance(default, (list, tuple)):
        return field(default_factory=lambda d=tuple(default): d, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Levels:
    """The three flight levels (paper Table I)."""

    ground: float = _f(0.0, "m", "ground level H_g", lo=0.0, hi=1e4)
    serve: float = _f(300.0, "m", "serving altitude H_Srv", lo=0.0, hi=2e4, lo_open=True)
    charge: float = _f(1400.0, "m", "charging altitude H_Chg, above the clouds", lo=0.0, hi=2e4, lo_open=True)


@dataclass(frozen=True)
class Airframe:
    """Rotorcraft parameters for the power model of Eq. 2-3 (paper Table I)."""

    weight_n: float = _f(5 * 9.8, "N", "UAV weight W (5 kg x 9.8 m/s^2)", lo=1e-2, hi=1e6)
    rho: float = _f(1.225, "kg/m^3", "air density", lo=1e-3, hi=100.0)
    rotor_radius: float = _f(0.3, "m", "radius of one rotor disk r_d", lo=1e-3, hi=100.0)
    n_rotors: int = _f(4, "", "rotor count; A = n_rotors * pi * r_d^2 (assumption A1)", lo=1, hi=1000)
    c_d0: float = _f(5e-4, "", "profile drag coefficient C_D0", lo=0.0, hi=1.0)
    sigma: float = _f(0.056, "", "rotor solidity sigma (blade area = sigma * A)", lo=0.0, hi=1.0)
    v_tip: float = _f(150.0, "m/s", "blade tip speed v_T", lo=0.0, hi=1000.0)
    profile_drag: bool = _f(True, "", "include P_drag of Eq. 2 (false = authors' code variant)")
    p_static: float = _f(5.0, "W", "static operational power P_static", lo=0.0, hi=1e6)
    p_tx: float = _f(0.0, "W", "communication power P_tx (neglected by the paper)", lo=0.0, hi=1e6)
    v_lv: float = _f(6.0, "m/s", "level (horizontal) speed", lo=0.0, hi=200.0, lo_open=True)
    v_up: float = _f(4.0, "m/s", "climb speed", lo=0.0, hi=200.0, lo_open=True)
    v_dn: float = _f(4.0, "m/s", "descent speed (magnitude)", lo=0.0, hi=200.0, lo_open=True)


@dataclass(frozen=True)
class Solar:
    """Solar radiation and harvest model, Eq. 4-5 (paper Table I)."""

    i_max: float = _f(2000.0, "W/m^2", "peak irradiance above the clouds I_max", lo=0.0, hi=1e5)
    k_c: float = _f(150.0, "W/m^2", "intensity threshold K_c", lo=1e-3, hi=1e5)
    eta_c: float = _f(0.25, "", "charging efficiency eta_c", lo=0.0, hi=1.0)
    panel_area: float = _f(1.0, "m^2", "solar panel area A_c", lo=0.0, hi=1e4)
    cloud_factor: tuple[float, ...] = _f(
        (), "", "optional per-hour harvest factor in [0, 1] (empty = clear sky)", lo=0.0, hi=1.0
    )
    model: str = _f(
        "paper", "", "irradiance: 'paper' (Eq. 4, I_max) or 'clearsky' (pvlib at the site and date)"
    )


@dataclass(frozen=True)
class Battery:
    capacity_wh: float = _f(600.0, "Wh", "battery capacity E_cap", lo=1e-3, hi=1e7)
    initial_wh: float = _f(600.0, "Wh", "battery at 00:00 (full by default)", lo=0.0, hi=1e7)


MAX_DAYS = 31  # the longest horizon, days
MAX_HOURS = 24 * MAX_DAYS


@dataclass(frozen=True)
class Fleet:
    n_uavs: int = _f(17, "", "fleet size N (paper: 15 and 17)", lo=1, hi=250)
    n_hours: int = _f(
        24, "h", "hourly slots in the horizon from 00:00 of site.date (24 per day)", lo=1, hi=MAX_HOURS
    )


@dataclass(frozen=True)
class Service:
    p_min: float = _f(0.85, "", "minimum user service rate per hour", lo=0.0, hi=1.0, lo_open=True)
    c_energy: float = _f(0.1, "users/Wh", "objective weight C on harvest - consumption", lo=0.0, hi=1e6)


@dataclass(frozen=True)
class Radio:
    """LTE OFDMA air-to-ground link, paper Sec. II-B, Eq. 1 (values and sources: docs/scenario-p2.md).

    The target area is the square [-area_m/2, area_m/2]^2, metres east/north of the site origin.
    """

    area_m: float = _f(
        2000.0, "m", "side of the square target area, centred on the origin", lo=0.0, lo_open=True
    )
    coverage_radius_m: float = _f(
        400.0, "m", "radius of each UAV's ground coverage disk (aperture under it)", lo=0.0, lo_open=True
    )
    f_c_hz: float = _f(2.0e9, "Hz", "carrier frequency f_c (LTE band 1 region)", lo=1e6, hi=1e11)
    eta_db: float = _f(1.0, "dB", "mean LoS excess path loss eta (Al-Hourani 2014, urban)", lo=0.0, hi=60.0)
    tx_psd_dbm_hz: float = _f(
        -43.0, "dBm/Hz", "UAV transmit power spectral density P_t (30 dBm over 20 MHz)", lo=-200.0, hi=30.0
    )
    noise_psd_dbm_hz: float = _f(
        -165.0, "dBm/Hz", "noise psd n_0 (-174 thermal + 9 dB UE noise figure)", lo=-250.0, hi=0.0
    )
    rb_bandwidth_hz: float = _f(
        180e3, "Hz", "bandwidth of one resource block W_RB (12 x 15 kHz)", lo=0.0, lo_open=True
    )
    rbs_per_uav: int = _f(100, "", "resource blocks per UAV (20 MHz LTE carrier)", lo=1, hi=10000)
    min_rate_bps: float = _f(1.0e6, "bit/s", "minimum user rate r_u", lo=0.0, lo_open=True)


# Users per hour, calibrated (python -m uav_twin.policies.p2.calibrate) so that the fewest serving UAVs
# reaching the 85 % service rate is, hour by hour, the authors' published profile (docs/scenario-p2.md).
_USERS_PER_HOUR = (
    0, 0, 0, 0, 0, 59, 159, 396, 402, 646, 647, 510, 514, 642, 643, 642, 644, 389, 400, 159, 159, 50, 0, 0,
)  # fmt: skip


@dataclass(frozen=True)
class Users:
    """Ground users per hour (paper Sec. II-A): a share p around hotspot centres, the rest uniform."""

    per_hour: tuple[int, ...] = _f(
        _USERS_PER_HOUR, "", "users in each hour (calibrated, docs/scenario-p2.md)", lo=0, hi=100000
    )
    hotspot_share: float = _f(0.9, "", "share p of users around hotspot centres", lo=0.0, hi=1.0)
    users_per_hotspot: int = _f(
        100, "", "one hotspot centre per this many users of the hour (rounded up)", lo=1
    )
    hotspot_sigma_m: float = _f(
        100.0, "m", "std. dev. of users around a hotspot centre", lo=0.0, lo_open=True
    )
    hotspot_margin_m: float = _f(200.0, "m", "hotspot centres keep this far inside the area's edge", lo=0.0)
    hotspot_min_sep_m: float = _f(
        500.0, "m", "hotspot centres keep this far apart (hard-core; relaxed when the area is full)", lo=0.0
    )
    seed: int = _f(2023, "", "seed of the hotspots' and users' placement", lo=0)


@dataclass(frozen=True)
class Reward:
    """P3 reward shaping (paper Sec. IV-B)."""

    c1: float = _f(1.0, "", "reward per UAV on the ground where landing pays", lo=0.0)
    c2: float = _f(1.0, "", "reward per UAV charging where charging pays", lo=0.0)
    p_c1: float = _f(-1000.0, "", "penalty for breaking C3.1 (sustainability)", hi=0.0, hi_open=True)
    p_c2: float = _f(-500.0, "", "penalty for breaking C3.2 (service rate)", hi=0.0, hi_open=True)
    energy_weight: float = _f(
        0.0, "", "weight of C x (harvest - consumption) added to r3 (0 = the paper's reward)", lo=0.0
    )


@dataclass(frozen=True)
class Site:
    """Where and when the simulated day happens."""

    origin_lat: float = _f(39.5070, "deg", "latitude of the area's origin (Oxford, Ohio)", lo=-90.0, hi=90.0)
    origin_lon: float = _f(-84.7452, "deg", "longitude of the origin", lo=-180.0, hi=180.0)
    origin_alt: float = _f(290.0, "m", "ground altitude (AMSL) at the origin", lo=-500.0, hi=9000.0)
    date: str = _f("2026-06-21", "", "date of the simulated day (YYYY-MM-DD), in site.timezone")
    timezone: str = _f(
        "America/New_York",
        "",
        "IANA time zone of the site: the plan's hours are its local hours (hour 0 is 00:00)",
    )
    home_spacing_m: float = _f(10.0, "m", "spacing of the UAVs' homes on a line east of the origin", lo=0.0)

    @property
    def hour_label(self) -> str:
        """The axis label of the plan's hours: local hours of the day, the zone named."""
        return f"hour of day ({self.timezone})"


_SECTIONS: dict[str, type] = {
    "levels": Levels,
    "airframe": Airframe,
    "solar": Solar,
    "battery": Battery,
    "fleet": Fleet,
    "service": Service,
    "radio": Radio,
    "users": Users,
    "reward": Reward,
    "site": Site,
}


@dataclass(frozen=True)
class Scenario:
    """Every parameter of a uav-twin run.  ``Scenario()`` is the paper's default."""

    levels: Levels = field(default_factory=Levels)
    airframe: Airframe = field(default_factory=Airframe)
    solar: Solar = field(default_factory=Solar)
    battery: Battery = field(default_factory=Battery)
    fleet: Fleet = field(default_factory=Fleet)
    service: Service = field(default_factory=Service)
    radio: Radio = field(default_factory=Radio)
    users: Users = field(default_factory=Users)
    reward: Reward = field(default_factory=Reward)
    site: Site = field(default_factory=Site)

    def __post_init__(self) -> None:
        for name, cls in _SECTIONS.items():
            sec = getattr(self, name)
            if not isinstance(sec, cls):
                raise ScenarioError(f"scenario.{name}: expected a {cls.__name__} section")
            for f in dataclasses.fields(sec):
                _check_range(f"{name}.{f.name}", getattr(sec, f.name), f.metadata)
        _check_consistency(self)

    # ----------------------------------------------------------------- helpers
    def home_xy(self, uav: int) -> tuple[float, float]:
        """Home of UAV ``uav`` (0-based), m east/north of origin, ``site.home_spacing_m`` apart."""
        return (uav * self.site.home_spacing_m, 0.0)

    @property
    def heights(self) -> tuple[float, float, float]:
        """Altitude of action 0 (ground), 1 (serve), 2 (charge), m."""
        return (self.levels.ground, self.levels.serve, self.levels.charge)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Plain dict of every field (tuples become lists), suitable for JSON/TOML."""
        out: dict[str, dict[str, Any]] = {}
        for name in _SECTIONS:
            sec = getattr(self, name)
            out[name] = {
                f.name: list(v) if isinstance(v := getattr(sec, f.name), tuple) else v
                for f in dataclasses.fields(sec)
            }
        return out

    @classmethod
    def from_dict(cls, data: Any, source: str = "scenario") -> Scenario:
        """Build from a (partial) dict; raises ScenarioError naming the bad field."""
        if not isinstance(data, dict):
            raise ScenarioError(f"{source}: expected a table of sections, got {type(data).__name__}")
        sections: dict[str, Any] = {}
        for name, values in data.items():
            if name not in _SECTIONS:
                raise ScenarioError(f"{source}: unknown section {name!r} (known: {', '.join(_SECTIONS)})")
            sec_cls = _SECTIONS[name]
            if not isinstance(values, dict):
                raise ScenarioError(f"{source}: section '{name}' must be a table of fields")
            hints = typing.get_type_hints(sec_cls)
            known = {f.name for f in dataclasses.fields(sec_cls)}
            kwargs = {}
            for key, value in values.items():
                if key not in known:
                    raise ScenarioError(
                        f"{source}: unknown field {f'{name}.{key}'!r} (known: {', '.join(sorted(known))})"
                    )
                try:
                    kwargs[key] = _coerce(f"{name}.{key}", value, hints[key])
                except ScenarioError as err:
                    raise ScenarioError(f"{source}: {err}") from None
            sections[name] = sec_cls(**kwargs)
        _check_site_zone(data.get("site"), source)
        try:
            return cls(**sections)
        except ScenarioError as err:
            raise ScenarioError(f"{source}: {err}") from None

    @property
    def n_days(self) -> int:
        """Days the horizon touches (hour 24 d is 00:00 of day d)."""
        return -(-self.fleet.n_hours // 24)

    def over_days(self, days: int) -> Scenario:
        """The same site and fleet over ``days`` whole days (``fleet.n_hours = 24 days``).

        The one-day scenario's ``users.per_hour`` and ``solar.cloud_factor`` repeat every day; a
        scenario that already spans ``days`` days with its own per-hour lists is returned as it is.
        The clear-sky sun moves on with the date (``site.date`` is day 0)."""
        if not 1 <= days <= MAX_DAYS:
            raise ScenarioError(f"--days: expected 1..{MAX_DAYS} days, got {days}")
        T = 24 * days
        if self.fleet.n_hours == T:
            return self
        if self.fleet.n_hours != 24:
            raise ScenarioError(
                f"--days {days}: the scenario plans {self.fleet.n_hours} hours; give it fleet.n_hours = 24 "
                f"(one day, repeated) or {T} with per-hour lists for every day"
            )
        cf = self.solar.cloud_factor
        return self.override(
            **{
                "fleet.n_hours": T,
                "users.per_hour": tuple(self.users.per_hour) * days,
                "solar.cloud_factor": tuple(cf) * days if cf else (),
            }
        )

    def override(self, **changes: Any) -> Scenario:
        """A copy with dotted fields replaced: ``s.override(**{"fleet.n_uavs": 15})``."""
        data = self.to_dict()
        for dotted, value in changes.items():
            sec, _, key = dotted.partition(".")
            if sec not in data or key not in data[sec]:
                raise ScenarioError(f"unknown scenario field '{dotted}'")
            data[sec][key] = list(value) if isinstance(value, tuple) else value
        return Scenario.from_dict(data)


def _check_site_zone(site: Any, source: str) -> None:
    """A scenario that moves the site names its time zone: the plan's hours are the site's local hours,
    and the paper's zone (Oxford, Ohio) is no default for another place."""
    if not isinstance(site, dict) or "timezone" in site:
        return
    paper = Site()
    moved = any(
        k in site and abs(float(site[k]) - getattr(paper, k)) > 1e-9 for k in ("origin_lat", "origin_lon")
    )
    if moved:
        raise ScenarioError(
            f"{source}: site.timezone: the site is moved (site.origin_lat / origin_lon) but its time zone is "
            "not given; add site.timezone = the site's IANA zone, e.g. 'Europe/Zurich' or 'UTC'"
        )


def _coerce(name: str, value: Any, hint: Any) -> Any:
    """Check a raw value against a field's type hint; ints are accepted for floats."""
    origin = typing.get_origin(hint)
    if origin is tuple:
        (elem, _) = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{name}: expected a list of {elem.__name__}, got {_tname(value)}")
        return tuple(_coerce(f"{name}[{i}]", v, elem) for i, v in enumerate(value))
    if hint is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{name}: expected true or false, got {_tname(value)}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{name}: expected an integer, got {_tname(value)}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{name}: expected a number, got {_tname(value)}")
        if not math.isfinite(value):
            raise ScenarioError(f"{name}: expected a finite number, got {value}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{name}: expected a string, got {_tname(value)}")
        return value
    raise ScenarioError(f"{name}: unsupported field type {hint}")  # pragma: no cover


def _tname(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"[:60]


def _check_range(name: str, value: Any, meta: Any) -> None:
    lo, hi = meta.get("lo"), meta.get("hi")
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            continue
        if not math.isfinite(v):
            raise ScenarioError(f"{name}: expected a finite number, got {v}")
        if lo is not None and (v < lo or (meta["lo_open"] and v == lo)):
            op = ">" if meta["lo_open"] else ">="
            raise ScenarioError(f"{name}: must be {op} {lo}, got {v}")
        if hi is not None and (v > hi or (meta["hi_open"] and v == hi)):
            op = "<" if meta["hi_open"] else "<="
            raise ScenarioError(f"{name}: must be {op} {hi}, got {v}")


def _check_consistency(s: Scenario) -> None:
    lv = s.levels
    if not lv.ground < lv.serve < lv.charge:
        raise ScenarioError(f"levels: need ground < serve < charge, got {lv.ground}, {lv.serve}, {lv.charge}")
    climb_s = (lv.charge - lv.ground) / s.airframe.v_up
    descend_s = (lv.charge - lv.ground) / s.airframe.v_dn
    if max(climb_s, descend_s) >= 3600.0:
        raise ScenarioError(
            "airframe.v_up/v_dn: moving between ground and charging level must take under one hour"
        )
    if s.battery.initial_wh > s.battery.capacity_wh:
        raise ScenarioError(
            f"battery.initial_wh: must be <= battery.capacity_wh ({s.battery.capacity_wh}), "
            f"got {s.battery.initial_wh}"
        )
    if len(s.users.per_hour) != s.fleet.n_hours:
        raise ScenarioError(
            f"users.per_hour: needs one count per hour ({s.fleet.n_hours}), got {len(s.users.per_hour)}"
        )
    if s.solar.cloud_factor and len(s.solar.cloud_factor) != s.fleet.n_hours:
        raise ScenarioError(
            f"solar.cloud_factor: needs one factor per hour ({s.fleet.n_hours}) or none, "
            f"got {len(s.solar.cloud_factor)}"
        )
    import datetime as _dt

    try:
        _dt.date.fromisoformat(s.site.date)
    except ValueError:
        raise ScenarioError(f"site.date: expected YYYY-MM-DD, got {s.site.date!r}") from None
    if s.solar.model not in ("paper", "clearsky"):
        raise ScenarioError(f"solar.model: expected 'paper' or 'clearsky', got {s.solar.model!r}")
    import zoneinfo

    try:
        zoneinfo.ZoneInfo(s.site.timezone)
    except (zoneinfo.ZoneInfoNotFoundError, ValueError):
        raise ScenarioError(
            f"site.timezone: unknown time zone {s.site.timezone!r} "
            "(an IANA name such as 'America/New_York' or 'UTC')"
        ) from None


#: scenarios shipped with uav-twin, by name (``--scenario city``); ``paper`` is the default
SHIPPED = ("paper", "city")


def shipped_scenario_path(name: str) -> Path:
    """The TOML file of a shipped scenario (``paper`` has none: it is the dataclass defaults)."""
    return Path(__file__).with_name("scenarios") / f"{name}.toml"


def load_scenario(path: str | Path | None) -> Scenario:
    """Load a TOML (``.toml``) or JSON scenario file, or a shipped scenario by name
    (:data:`SHIPPED`, where no file of that name exists); ``None`` gives the default (the paper's)."""
    p = Path("paper" if path is None else path)
    if path is None or (str(p) in SHIPPED and not p.exists()):
        if str(p) == "paper":
            return Scenario()
        p = shipped_scenario_path(str(p))
    if not p.is_file():
        raise ScenarioError(
            f"{p}: scenario file not found (pass an existing .toml or .json file, or a shipped "
            f"scenario: {', '.join(SHIPPED)})"
        )
    text = p.read_text(encoding="utf-8", errors="replace")
    try:
        data = json.loads(text) if p.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as err:
        kind = "JSON" if p.suffix.lower() == ".json" else "TOML"
        raise ScenarioError(f"{p}: not valid {kind}: {err}".splitlines()[0]) from None
    return Scenario.from_dict(data, source=str(p))


def save_scenario(scenario: Scenario, path: str | Path) -> None:
    """Write every field, atomically; TOML unless the suffix is ``.json``."""
    p = Path(path)
    if p.suffix.lower() == ".json":
        atomic_write_text(p, json.dumps(scenario.to_dict(), indent=2) + "\n")
    else:
        import tomli_w

        atomic_write_text(p, tomli_w.dumps(scenario.to_dict()))


def field_docs() -> list[tuple[str, Any, str, str]]:
    """(dotted name, default, unit, doc) for every field, for docs and ``scenario show``."""
    rows = []
    default = Scenario()
    for name, cls in _SECTIONS.items():
        for f in dataclasses.fields(cls):
            rows.append(
                (
                    f"{name}.{f.name}",
                    getattr(getattr(default, name), f.name),
                    f.metadata["unit"],
                    f.metadata["doc"],
                )
            )
    return rows
