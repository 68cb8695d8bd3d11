"""Where a SITL autopilot is, and the command line that starts one vehicle of it.

Three layouts are accepted for each autopilot (:func:`find_build`):

- **ArduPilot** checkout after ``./waf configure --board sitl && ./waf copter``:
  ``build/sitl/bin/arducopter`` with ``Tools/autotest/default_params/copter.parm``; started as
  ``sim_vehicle.py`` starts it: ``arducopter --model quad --speedup S -I N --sysid ID -w
  --defaults copter.parm --home LAT,LON,ALT,HDG --serial0 udpclient:127.0.0.1:PORT`` (and
  ``--start-time UNIX_S`` for the vehicle's UTC at boot), in a working folder of its own.
- **PX4-Autopilot** checkout after ``make px4_sitl``: ``build/px4_sitl_default/bin/px4`` with
  ``build/px4_sitl_default/etc`` (the build folder itself is accepted too); started as PX4's
  own launch scripts start it: ``px4 -d ETC -w WORK -i N`` with ``PX4_SIM_MODEL=sihsim_quadx``,
  ``PX4_SIMULATOR=sihsim`` (the built-in SIH simulator, no Gazebo), ``PX4_SIM_SPEED_FACTOR=S`` and
  ``PX4_HOME_LAT / _LON / _ALT``.
- a **wrapper folder** holding ``arducopter/run.sh`` and ``px4/run.sh`` (``run.sh PORT SPEEDUP
  INSTANCE --home ...`` / ``run.sh SPEED INSTANCE`` with ``PX4_HOME_*``), or one of those folders.

A bare binary is named with ``--sitl-bin FILE`` (ArduPilot's defaults with ``--sitl-params FILE``, else
the checkout's ``copter.parm`` found from the binary's place; PX4's ``etc/`` beside its ``bin/``).  With
nothing named, ``UAV_TWIN_SITL_DIR`` (one folder, or several separated by ``:``) is searched; with
neither, :class:`SitlError` says what to pass.  A binary is checked before anything starts: an
executable ELF file that holds the autopilot's own strings.
"""

from __future__ import annotations

import mmap
import os
from dataclasses import dataclass
from pathlib import Path

from uav_twin.twin.model.errors import UavTwinError

AUTOPILOTS = ("ardupilot", "px4")
SITL_ENV = "UAV_TWIN_SITL_DIR"
WRAPPER_FOLDERS = {"ardupilot": "arducopter", "px4": "px4"}
RUN_SH, BINARY = "run.sh", "binary"  # SitlBuild.layout

AP_BIN = Path("build/sitl/bin/arducopter")
AP_PARAMS = Path("Tools/autotest/default_params/copter.parm")
PX4_BUILD = Path("build/px4_sitl_default")
PX4_MODEL = "sihsim_quadx"  # PX4's SIH quadrotor airframe (etc/init.d-posix/airframes/*_sihsim_quadx)

#: what each autopilot's layouts are, for the errors
LOOKED_FOR = {
    "ardupilot": f"an ArduPilot checkout after ./waf copter ({AP_BIN}, {AP_PARAMS}) or a folder with "
    "arducopter/run.sh",
    "px4": f"a PX4-Autopilot checkout after make px4_sitl ({PX4_BUILD}/bin/px4, {PX4_BUILD}/etc) or a "
    "folder with px4/run.sh",
}
#: the flag that names a bare binary instead
BIN_FLAGS = {
    "ardupilot": "--sitl-bin FILE (an arducopter) with --sitl-params FILE (its copter.parm)",
    "px4": "--sitl-bin FILE (a px4 with etc/ beside its bin/)",
}
#: the binary, as the errors name it, the command that builds it and where that leaves it
BINARY_NAMES = {
    "ardupilot": ("an ArduCopter SITL binary", "./waf configure --board sitl && ./waf copter", AP_BIN),
    "px4": ("a PX4 SITL binary", "make px4_sitl", PX4_BUILD / "bin" / "px4"),
}
#: bytes every SITL binary of that autopilot holds (its firmware name and a SITL command-line option;
#: PX4's shell prompt and its POSIX start-up folder)
MARKERS = {"ardupilot": (b"ArduCopter", b"--speedup"), "px4": (b"pxh>", b"init.d-posix")}
ELF = b"\x7fELF"


class SitlError(UavTwinError):
    """A SITL build is missing, or a SITL vehicle cannot be started."""


@dataclass(frozen=True)
class SitlBuild:
    """One autopilot's SITL build.  ``layout`` RUN_SH: ``root`` holds the wrapper ``run.sh``;
    BINARY: ``binary`` is started directly, with ``data`` its defaults (ArduPilot's copter.parm) or its
    ROMFS folder (PX4's etc/)."""

    autopilot: str  # "ardupilot" | "px4"
    root: Path
    layout: str = RUN_SH
    binary: Path | None = None
    data: Path | None = None

    @property
    def run_sh(self) -> Path:
        return self.root / RUN_SH

    @property
    def program(self) -> Path:
        """What is executed: the wrapper or the binary."""
        return self.binary if self.binary is not None else self.run_sh

    @property
    def bin_dir(self) -> Path:
        """The folder of PX4's ``px4`` and its ``px4-*`` command links."""
        return self.binary.parent if self.binary is not None else self.root / "bin"


def check_binary(path: Path, autopilot: str, where: str) -> Path:
    """``path`` (absolute) when it is an executable SITL binary of ``autopilot``; else one line that
    begins with ``where`` (the flag and what it named)."""
    name, build, built = BINARY_NAMES[autopilot]
    fix = f"build one with {build} (it leaves {built})"
    if not path.is_file():
        raise SitlError(f"{where}: no such file; {fix}")
    if not os.access(path, os.X_OK):
        raise SitlError(f"{where}: not executable; chmod +x it, or {fix}")
    try:
        with open(path, "rb") as f:
            if f.read(4) != ELF:
                raise SitlError(f"{where}: not {name} (not an ELF executable); {fix}")
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
                missing = [s.decode() for s in MARKERS[autopilot] if m.find(s) < 0]
    except OSError as err:
        raise SitlError(f"{where}: cannot read it ({err.strerror}); {fix}") from None
    if missing:
        raise SitlError(f"{where}: not {name} ({missing[0]!r} is not in it); {fix}")
    return path.absolute()


def _ardupilot_params(binary: Path, params: str | Path | None) -> Path:
    """ArduPilot's defaults file: ``params`` if given, else the checkout's copter.parm found from the
    binary (``build/sitl/bin/arducopter`` -> ``Tools/autotest/default_params/copter.parm``)."""
    if params is not None:
        p = Path(params)
        if not p.is_file():
            raise SitlError(f"--sitl-params {p}: no such file; give ArduPilot's {AP_PARAMS}")
        return p.absolute()
    for cand in (Path(binary).parent.parent.parent.parent / AP_PARAMS, Path(binary).parent / AP_PARAMS.name):
        if cand.is_file():
            return cand.absolute()
    raise SitlError(
        f"--sitl-bin {binary}: no {AP_PARAMS} found from it; give --sitl-params FILE (its copter.parm)"
    )


def _px4_etc(binary: Path, flag: str) -> Path:
    etc = Path(binary).parent.parent / "etc"
    if not (etc / "init.d-posix").is_dir():
        raise SitlError(
            f"{flag} {binary}: no etc/init.d-posix beside its bin/ (PX4's {PX4_BUILD} layout); give "
            "--sitl-dir the PX4-Autopilot checkout or its build folder"
        )
    airframes = list((etc / "init.d-posix" / "airframes").glob(f"*_{PX4_MODEL}"))
    if not airframes:
        raise SitlError(
            f"{flag} {binary}: its etc/ has no {PX4_MODEL} airframe; build PX4 with SIH (make px4_sitl)"
        )
    return etc.absolute()


def from_binary(autopilot: str, binary: str | Path, params: str | Path | None = None) -> SitlBuild:
    """The build of a bare binary (``--sitl-bin``), checked."""
    b = check_binary(Path(binary), autopilot, f"--sitl-bin {binary}")
    if autopilot == "ardupilot":
        return SitlBuild(autopilot, b.parent, BINARY, b, _ardupilot_params(b, params))
    if params is not None:
        raise SitlError("--sitl-params: ArduPilot's defaults file; PX4 reads its own etc/ (leave it out)")
    return SitlBuild(autopilot, b.parent, BINARY, b, _px4_etc(b, "--sitl-bin"))


def _in_folder(autopilot: str, d: Path, params: str | Path | None) -> SitlBuild | None:
    """The build of ``autopilot`` in folder ``d`` in any layout, or None when ``d`` holds none."""
    for cand in (d / WRAPPER_FOLDERS[autopilot], d):
        if (cand / RUN_SH).is_file():
            if params is not None:
                raise SitlError(f"--sitl-params: {cand / RUN_SH} loads its own defaults; leave it out")
            return SitlBuild(autopilot, cand.resolve())  # run.sh finds its files by its own place
    flag = f"--sitl-dir {d}:"
    if autopilot == "ardupilot":
        binary = d / AP_BIN
        if binary.exists():
            b = check_binary(binary, autopilot, f"--sitl-dir {d}: {AP_BIN}")
            p = params if params is not None else (d / AP_PARAMS if (d / AP_PARAMS).is_file() else None)
            if p is None:
                raise SitlError(f"{flag} no {AP_PARAMS} beside {AP_BIN}; give --sitl-params FILE")
            return SitlBuild(autopilot, d.absolute(), BINARY, b, _ardupilot_params(b, p))
        if (d / AP_PARAMS).is_file() or (d / "ArduCopter").is_dir():
            raise SitlError(
                f"{flag} an ArduPilot checkout without {AP_BIN}: build it ({BINARY_NAMES[autopilot][1]}) "
                "or give --sitl-bin FILE"
            )
        return None
    if params is not None:
        raise SitlError("--sitl-params: ArduPilot's defaults file; PX4 reads its own etc/ (leave it out)")
    for build in (d / PX4_BUILD, d):
        if (build / "bin" / "px4").exists():
            b = check_binary(build / "bin" / "px4", autopilot, f"--sitl-dir {d}: {build / 'bin' / 'px4'}")
            return SitlBuild(autopilot, build.absolute(), BINARY, b, _px4_etc(b, "--sitl-dir"))
    if (d / "ROMFS").is_dir() or (d / "boards" / "px4").is_dir():
        raise SitlError(
            f"{flag} a PX4-Autopilot checkout without {PX4_BUILD}/bin/px4: build it (make px4_sitl)"
        )
    return None


def env_dirs() -> list[Path]:
    """The folders ``UAV_TWIN_SITL_DIR`` names (``:``-separated), in order."""
    return [Path(s) for s in os.environ.get(SITL_ENV, "").split(os.pathsep) if s]


def find_build(
    autopilot: str,
    sitl_dir: str | Path | None = None,
    *,
    sitl_bin: str | Path | None = None,
    sitl_params: str | Path | None = None,
) -> SitlBuild:
    """The SITL build of ``autopilot``: ``sitl_bin``, else in ``sitl_dir``, else in the folders of
    ``UAV_TWIN_SITL_DIR``; :class:`SitlError` (one line: the layouts looked for, the flag to pass)."""
    if autopilot not in AUTOPILOTS:
        raise SitlError(f"--sitl {autopilot!r}: expected one of {', '.join(AUTOPILOTS)}")
    if sitl_bin is not None:
        if sitl_dir is not None:
            raise SitlError("--sitl-bin and --sitl-dir: give one of them")
        return from_binary(autopilot, sitl_bin, sitl_params)
    if sitl_dir is not None:
        d = Path(sitl_dir)
        if not d.is_dir():
            raise SitlError(
                f"--sitl-dir {d}: no such folder; give {LOOKED_FOR[autopilot]}, or {BIN_FLAGS[autopilot]}"
            )
        build = _in_folder(autopilot, d, sitl_params)
        if build is None:
            raise SitlError(
                f"--sitl-dir {d}: no {autopilot} SITL build there; looked for {LOOKED_FOR[autopilot]}"
            )
        return build
    for d in env_dirs():
        build = _in_folder(autopilot, d, sitl_params) if d.is_dir() else None
        if build is not None:
            return build
    if env_dirs():
        raise SitlError(
            f"no {autopilot} SITL build in {SITL_ENV}={os.environ[SITL_ENV]}: looked for "
            f"{LOOKED_FOR[autopilot]}; give --sitl-dir DIR or {BIN_FLAGS[autopilot]}"
        )
    raise SitlError(
        f"no {autopilot} SITL build named: give --sitl-dir DIR ({LOOKED_FOR[autopilot]}), or "
        f"{BIN_FLAGS[autopilot]}, or set {SITL_ENV}=DIR"
    )


@dataclass(frozen=True)
class Launch:
    """One vehicle's start: ``argv``, run in ``cwd`` with ``env`` added to the environment."""

    argv: list[str]
    env: dict[str, str]


def launch(
    build: SitlBuild,
    *,
    port: int,
    instance: int,
    sysid: int,
    home: tuple[float, float, float],
    speedup: float,
    start_unix: float | None,
    work: Path,
) -> Launch:
    """The command line of one vehicle of ``build``: MAVLink to 127.0.0.1:``port`` (ArduPilot),
    instance ``instance``, system id ``sysid`` (ArduPilot; PX4's is instance + 1), at ``home``
    (lat deg, lon deg, alt m AMSL), ``speedup`` simulated s per wall s, ArduPilot's UTC at boot
    ``start_unix``; its working state under ``work``."""
    lat, lon, alt = home
    speed = f"{speedup:g}"
    if build.autopilot == "ardupilot":
        where = ["--home", f"{lat:.7f},{lon:.7f},{alt:.2f},0"]
        when = ["--start-time", str(int(start_unix))] if start_unix is not None else []
        if build.layout == RUN_SH:
            argv = [str(build.run_sh), str(port), speed, str(instance), *where, *when]
            return Launch(argv, {"SITL_DIR": str(work), "SYSID": str(sysid)})
        argv = [
            str(build.binary),
            "--model",
            "quad",
            "--speedup",
            speed,
            f"-I{instance}",
            "--sysid",
            str(sysid),
        ]
        argv += [
            "-w",
            "--defaults",
            str(build.data),
            *where,
            "--serial0",
            f"udpclient:127.0.0.1:{port}",
            *when,
        ]
        return Launch(argv, {})
    env = {"PX4_HOME_LAT": f"{lat:.7f}", "PX4_HOME_LON": f"{lon:.7f}", "PX4_HOME_ALT": f"{alt:.2f}"}
    if build.layout == RUN_SH:
        return Launch([str(build.run_sh), speed, str(instance)], {**env, "PX4_DIR": str(work / "px4")})
    (work / "px4").mkdir(parents=True, exist_ok=True)
    env.update(PX4_SIM_MODEL=PX4_MODEL, PX4_SIMULATOR="sihsim", PX4_SIM_SPEED_FACTOR=speed)
    argv = [str(build.binary), "-d", str(build.data), "-w", str(work / "px4"), "-i", str(instance)]
    return Launch(argv, env)
