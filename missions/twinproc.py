"""The embedded twin as the executor runs it: in-process (:class:`twin.emulator.fleet.FleetEmulator`) or in a
child process (:class:`FleetProcess`, ``python -c`` with a line protocol on its stdin, so the twin
and the executor each get a core and a GIL)."""

from __future__ import annotations

import bisect
import contextlib
import itertools
import json
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from uav_twin.missions.plan import Plan
from uav_twin.missions.vehicles import twin_record
from uav_twin.twin.model.errors import UavTwinError

if TYPE_CHECKING:
    from uav_twin.missions.config import FaultConfig, RunConfig, TwinConfig
    from uav_twin.missions.vehicles import Vehicles
    from uav_twin.twin.emulator.faults import VehicleFault
    from uav_twin.twin.emulator.fleet import FleetEmulator
    from uav_twin.twin.emulator.netem import LinkFaults
    from uav_twin.twin.model.scenario import Scenario


def _link_faults(plan: Plan, faults: FaultConfig) -> dict[int, LinkFaults] | None:
    if faults.link is None:
        return None
    idx = range(plan.n_uavs) if faults.faulty_uavs is None else sorted(faults.faulty_uavs)
    return {i: faults.link for i in idx}


def _vehicle_options(twin: TwinConfig, t0_s: float, initial_wh: list[float] | None) -> dict[str, Any]:
    """The twin's vehicle options: the autopilot it claims (``twin.autopilot``) and its timing
    (``twin.timing``), when its day starts (``t0_s``, s since 00:00) and its batteries then
    (``initial_wh``, Wh; None: the scenario's)."""
    return {
        "autopilot": twin.autopilot,
        "timing": twin.timing,
        "t0_s": float(t0_s),
        "initial_wh": initial_wh,
    }


def start_fleet(
    plan: Plan, cfg: RunConfig, t0_s: float = 0.0, initial_wh: list[float] | None = None
) -> Vehicles:
    """Start the embedded twin for ``plan`` as the run's config says (its processes, faults, autopilot),
    its day from ``t0_s`` with batteries ``initial_wh``."""
    faults = cfg.faults
    scen = faults.twin_scenario if faults.twin_scenario is not None else plan.scenario
    lf = _link_faults(plan, faults)
    common = {
        "link_faults": lf,
        "fault_seed": faults.seed,
        "faults": list(faults.vehicle),
        "avoid_ports": sorted(cfg.avoid_ports),
    }
    if cfg.twin.process:
        make = FleetProcess if cfg.twin.shards <= 1 else FleetShards
        extra = {} if cfg.twin.shards <= 1 else {"shards": cfg.twin.shards}
        return make(
            scen,
            plan.n_uavs,
            cfg.base_port,
            cfg.speed,
            **common,
            **extra,
            **_vehicle_options(cfg.twin, t0_s, initial_wh),
        )
    try:
        from uav_twin.twin.emulator.fleet import FleetEmulator
    except ImportError as err:  # pragma: no cover - the twin ships with uav-twin
        raise UavTwinError(f"the embedded twin is not available ({err}); use --connect") from None
    fleet = FleetEmulator(
        scen,
        n_uavs=plan.n_uavs,
        base_port=cfg.base_port,
        speed=cfg.speed,
        bind="127.0.0.1",
        start_paused=True,
        **common,
        **_vehicle_options(cfg.twin, t0_s, initial_wh),
    )
    fleet.start()
    return InProcessFleet(fleet)


class InProcessFleet:
    """:class:`twin.emulator.fleet.FleetEmulator` in the executor's process (its threads) as the run's
    :class:`missions.vehicles.Vehicles`."""

    def __init__(self, fleet: FleetEmulator):
        self.fleet = fleet
        self.clock = fleet.clock

    def dead(self) -> list[str]:
        return []

    def set_muted(self, muted: bool) -> bool:
        self.fleet.set_muted(muted)
        return True

    def unplug(self, i: int, wall_s: float) -> bool:
        self.fleet.unplug(i, wall_s)
        return True

    def sync(self) -> None:
        return None  # the same process: applied at once

    def stats(self) -> dict[str, Any]:
        return self.fleet.stats()

    def record(self, received: int) -> dict[str, Any]:
        return twin_record(self.stats(), received)

    def stop(self) -> None:
        self.fleet.stop()


# --------------------------------------------------------------------------- the twin in a process
def _fleet_child() -> None:
    """Child process (``python -c``): run a FleetEmulator; commands come as lines on stdin.

    First line: JSON ``{"scenario", "n", "base_port", "speed"}`` (and optionally ``link_faults``
    ``{index: LinkFaults fields}``, ``fault_seed``, ``faults`` ``[[uav, at_s, kind, value]]``,
    ``autopilot`` ``"px4"`` | ``"ardupilot"``, ``timing`` ``"ideal"`` | ``"autopilot"``,
    ``t0_s`` (the day starts there, s since 00:00),
    ``initial_wh`` (one battery per vehicle, Wh, or one for all),
    ``first_uav`` (a shard: its vehicles are the fleet's first_uav ..)).  Then
    ``limit T`` (sim s, or ``none``), ``resume``, ``mute``, ``stats``, ``unplug I WALL_S``,
    ``fault I KIND VALUE [AT_S]``, ``stop``.  Answers are JSON lines on stdout.
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the executor's: it lands the UAVs, then stops us

    def say(obj: Any) -> None:
        sys.stdout.write(json.dumps(obj) + "\n")
        sys.stdout.flush()

    cfg = json.loads(sys.stdin.readline())
    try:
        fleet = _child_fleet(cfg)
        fleet.start()
    except UavTwinError as err:
        say({"error": str(err)})
        return
    say({"ready": fleet.clock.epoch_unix})
    try:
        for line in sys.stdin:
            cmd, _, arg = line.strip().partition(" ")
            if cmd == "limit":
                fleet.clock.set_limit(None if arg == "none" else float(arg))
            elif cmd == "resume":
                fleet.clock.resume()
            elif cmd == "mute":
                fleet.set_muted(True)
                say({"ok": True})
            elif cmd == "stats":
                say(fleet.stats())
            elif cmd == "unplug":  # unplug I WALL_S
                i, wall_s = arg.split()
                fleet.unplug(int(i), float(wall_s))
            elif cmd == "fault":  # fault I KIND VALUE [AT_S]
                a = arg.split()
                fleet.schedule_fault(int(a[0]), a[1], float(a[2]), float(a[3]) if len(a) > 3 else None)
            elif cmd == "stop":
                break
    except (KeyboardInterrupt, OSError, ValueError):
        pass
    finally:
        fleet.stop()


def _floats(x: Any) -> float | list[float]:
    return float(x) if isinstance(x, int | float) else [float(e) for e in x]


def _child_fleet(cfg: dict[str, Any]) -> Any:
    """The child's FleetEmulator from its config line (see :func:`_fleet_child`)."""
    from uav_twin.twin.emulator.faults import VehicleFault
    from uav_twin.twin.emulator.fleet import FleetEmulator
    from uav_twin.twin.emulator.netem import LinkFaults
    from uav_twin.twin.model.scenario import Scenario

    return FleetEmulator(
        Scenario.from_dict(cfg["scenario"]),
        n_uavs=cfg["n"],
        base_port=cfg["base_port"],
        speed=cfg["speed"],
        bind="127.0.0.1",
        start_paused=True,
        link_faults={int(i): LinkFaults(**f) for i, f in (cfg.get("link_faults") or {}).items()},
        fault_seed=int(cfg.get("fault_seed", 0)),
        faults=[VehicleFault(*f) for f in cfg.get("faults", ())],
        autopilot=cfg.get("autopilot", "px4"),
        timing=cfg.get("timing", "ideal"),
        t0_s=float(cfg.get("t0_s", 0.0)),
        initial_wh=cfg.get("initial_wh"),
        first_uav=int(cfg.get("first_uav", 0)),
        avoid_ports=cfg.get("avoid_ports", ()),
    )


class _ClockProxy:
    """The parts of the twin's clock the executor uses, across the process boundary."""

    def __init__(self, proc: FleetProcess, speed: float | None, epoch_unix: float):
        self.is_max = speed is None
        self.epoch_unix = epoch_unix
        self._proc = proc
        self._sent: float | None = None
        self.paused = True

    def now(self) -> float:
        return self.t0_s  # used only before the first SYSTEM_TIME (the paused start)

    def set_limit(self, sim_t: float | None) -> None:
        if sim_t != self._sent:  # the executor moves it in 10 s steps: a line per step
            self._sent = sim_t
            self._proc.send("limit none" if sim_t is None else f"limit {sim_t:.3f}")

    def resume(self) -> None:
        self.paused = False
        self._proc.send("resume")


class FleetProcess:
    """:class:`twin.emulator.fleet.FleetEmulator` in a child process, with the calls the executor makes:
    ``clock.set_limit``, ``clock.resume``, ``set_muted``, ``stats``, ``stop``.  The twin and the
    executor then each have a core (and a GIL) of their own."""

    def __init__(
        self,
        scenario: Scenario,
        n: int,
        base_port: int,
        speed: float | None,
        timeout_s: float = 60.0,
        link_faults: dict[int, LinkFaults] | None = None,
        fault_seed: int = 0,
        faults: Sequence[VehicleFault] = (),
        autopilot: str = "px4",
        timing: str = "ideal",
        t0_s: float = 0.0,
        initial_wh: float | list[float] | None = None,
        first_uav: int = 0,
        avoid_ports: Sequence[int] = (),
    ):
        import dataclasses
        import subprocess

        code = "from uav_twin.missions.twinproc import _fleet_child; _fleet_child()"
        self._p = subprocess.Popen(
            [sys.executable, "-c", code],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            bufsize=1,
        )
        cfg = {
            "scenario": scenario.to_dict(),
            "n": n,
            "base_port": base_port,
            "speed": speed,
            "link_faults": {str(i): dataclasses.asdict(f) for i, f in (link_faults or {}).items()},
            "fault_seed": fault_seed,
            "faults": [[f.uav, f.at_s, f.kind, f.value] for f in faults],
            "autopilot": autopilot,
            "timing": timing,
            "t0_s": t0_s,
            "initial_wh": None if initial_wh is None else _floats(initial_wh),
            "first_uav": int(first_uav),
            "avoid_ports": [int(p) for p in avoid_ports],
        }
        self.send(json.dumps(cfg))
        first = self._answer(timeout_s)
        if "error" in first:
            self.stop()
            raise UavTwinError(first["error"])
        self.clock = _ClockProxy(self, speed, first["ready"])
        self.clock.t0_s = float(t0_s)

    def send(self, line: str) -> None:
        with contextlib.suppress(OSError, ValueError):
            self._p.stdin.write(line + "\n")
            self._p.stdin.flush()

    def _answer(self, timeout_s: float) -> dict[str, Any]:
        import select as _select

        ready, _, _ = _select.select([self._p.stdout], [], [], timeout_s)
        line = self._p.stdout.readline() if ready else ""
        if not line:
            self.stop()
            raise UavTwinError("the embedded twin did not start (or stopped); run with --connect to see why")
        return json.loads(line)

    def dead(self) -> list[str]:
        return []

    def set_muted(self, muted: bool) -> bool:
        if muted:
            self.send("mute")
            self._answer(10.0)
        return True

    def stats(self) -> dict[str, Any]:
        self.send("stats")
        return self._answer(10.0)

    def sync(self) -> None:
        """A round trip: the child has applied every line sent before."""
        self.stats()

    def record(self, received: int) -> dict[str, Any]:
        return twin_record(self.stats(), received)

    def unplug(self, i: int, wall_s: float) -> bool:
        """Vehicle ``i``'s link silent both ways for ``wall_s`` wall seconds (FleetEmulator.unplug)."""
        self.send(f"unplug {int(i)} {float(wall_s)!r}")
        return True

    def schedule_fault(self, i: int, kind: str, value: float = 0.0, at_s: float | None = None) -> None:
        self.send(f"fault {int(i)} {kind} {float(value)!r}" + ("" if at_s is None else f" {float(at_s)!r}"))

    def stop(self) -> None:
        import subprocess

        if self._p.poll() is None:
            self.send("stop")
            try:
                self._p.wait(10.0)
            except subprocess.TimeoutExpired:
                self._p.kill()
                self._p.wait(5.0)
        for f in (self._p.stdin, self._p.stdout):
            with contextlib.suppress(OSError, ValueError):
                f.close()


class _ShardClock:
    """The shards' clocks as one: limits and resumes go to every shard."""

    def __init__(self, clocks: list[_ClockProxy]):
        self._clocks = clocks
        self.is_max = clocks[0].is_max
        self.epoch_unix = clocks[0].epoch_unix
        self.t0_s = clocks[0].t0_s

    @property
    def paused(self) -> bool:
        return any(c.paused for c in self._clocks)

    def now(self) -> float:
        return self.t0_s

    def set_limit(self, sim_t: float | None) -> None:
        for c in self._clocks:
            c.set_limit(sim_t)

    def resume(self) -> None:
        for c in self._clocks:
            c.resume()


_MAX_STATS = {"heartbeat_max_gap_s", "max_turn_s"}


class FleetShards:
    """The embedded twin as ``shards`` child processes (:class:`FleetProcess`), each flying a contiguous
    share of the fleet (:class:`twin.emulator.fleet.FleetEmulator` with ``first_uav``) on its own core,
    with the calls the executor makes.  Each shard's clock runs to the executor's limits on its own; the run's
    time is the slowest vehicle's (:class:`missions.clocks.VehicleClocks`).  Vehicle indices are the
    fleet's, 0-based."""

    def __init__(
        self,
        scenario: Scenario,
        n: int,
        base_port: int,
        speed: float | None,
        shards: int = 2,
        link_faults: dict[int, LinkFaults] | None = None,
        fault_seed: int = 0,
        faults: Sequence[VehicleFault] = (),
        initial_wh: float | list[float] | None = None,
        **vehicle: Any,
    ):
        import dataclasses

        k = max(1, min(int(shards), n))
        cuts = [round(j * n / k) for j in range(k + 1)]
        self.first = cuts[:-1]
        self.parts: list[FleetProcess] = []
        try:
            for a, b in itertools.pairwise(cuts):
                mine = None if initial_wh is None or isinstance(initial_wh, int | float) else initial_wh[a:b]
                self.parts.append(
                    FleetProcess(
                        scenario,
                        b - a,
                        base_port,
                        speed,
                        link_faults={i - a: f for i, f in (link_faults or {}).items() if a <= i < b},
                        fault_seed=fault_seed,
                        faults=[dataclasses.replace(f, uav=f.uav - a) for f in faults if a <= f.uav < b],
                        initial_wh=initial_wh if mine is None else mine,
                        first_uav=a,
                        **vehicle,
                    )
                )
        except BaseException:
            self.stop()
            raise
        self.clock = _ShardClock([p.clock for p in self.parts])

    def _part(self, i: int) -> tuple[FleetProcess, int]:
        """(the shard flying fleet vehicle ``i``, its index there)."""
        k = bisect.bisect_right(self.first, i) - 1
        return self.parts[k], i - self.first[k]

    def dead(self) -> list[str]:
        return []

    def set_muted(self, muted: bool) -> bool:
        for p in self.parts:
            p.set_muted(muted)
        return True

    def sync(self) -> None:
        for p in self.parts:
            p.sync()

    def record(self, received: int) -> dict[str, Any]:
        return twin_record(self.stats(), received)

    def stats(self) -> dict[str, Any]:
        """Every shard's counters summed (worst gaps: the largest; ``sim_s``: the slowest shard's;
        ``vehicles``: in fleet order)."""
        parts = [p.stats() for p in self.parts]
        out: dict[str, Any] = {}
        for key, v in parts[0].items():
            vals = [st[key] for st in parts]
            if isinstance(v, list):
                out[key] = [x for part in vals for x in part]
            elif key in _MAX_STATS:
                out[key] = max(vals)
            elif key == "sim_s":
                out[key] = min(vals)
            else:
                out[key] = sum(vals)
        return out

    def unplug(self, i: int, wall_s: float) -> bool:
        p, j = self._part(i)
        return p.unplug(j, wall_s)

    def schedule_fault(self, i: int, kind: str, value: float = 0.0, at_s: float | None = None) -> None:
        p, j = self._part(i)
        p.schedule_fault(j, kind, value, at_s)

    def stop(self) -> None:
        for p in self.parts:
            p.stop()
