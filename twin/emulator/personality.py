"""What the twin does differently as PX4 or as ArduPilot (ArduCopter): one table per autopilot.

A :class:`Personality` holds every difference the twin reproduces, as data; the vehicle
(:mod:`twin.emulator.vehicle`, :mod:`twin.emulator.autopilot`), its parameter table
(:mod:`twin.emulator.params`) and its MAVLink endpoint (:mod:`twin.emulator.link`) read these fields
instead of asking "which autopilot is this?".
Each entry was observed on the autopilot's SITL build; ``docs/autopilots.md`` names where, and the
conformance suite (``tests/conformance``) checks the twin against the SITL build on each point.

Mode names are the autopilot's own ("AUTO.MISSION", "AUTO"); each mode has a role, which is what
the vehicle does when it is switched to it: ``mission`` (run the mission), ``hold`` (hold where it
is), ``takeoff``, ``land``, ``rtl``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from uav_twin.twin.model.errors import UavTwinError

# MAV_PARAM_TYPE
INT8, INT16, INT32, REAL32 = 2, 4, 6, 9
# MAV_MODE_FLAG
_CUSTOM, _STABILIZE, _GUIDED, _AUTO, _MANUAL = 1, 16, 8, 4, 64
# MAV_STATE
BOOT, STANDBY, ACTIVE = 1, 3, 4
# MAV_CMD / MAV_FRAME values the tables name
NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF, NAV_DELAY = 16, 19, 21, 22, 93
FRAME_GLOBAL, FRAME_MISSION, FRAME_REL, FRAME_GLOBAL_INT, FRAME_REL_INT = 0, 2, 3, 5, 6


@dataclass(frozen=True)
class Mode:
    """One flight mode: its HEARTBEAT custom_mode, the base_mode flags besides CUSTOM and ARMED, and
    its role (what the vehicle does in it)."""

    custom_mode: int
    base_flags: int
    role: str


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, MAV_PARAM_TYPE, default, and ``scale``: its unit per SI unit (100 for
    cm/s and cm).  ``speed`` names the scenario speed (``v_up``, ``v_dn``, ``v_lv``, m/s) that gives
    the default instead, at least ``floor``; ``writable`` False: setting it changes nothing."""

    name: str
    ptype: int = REAL32
    default: float = 0.0
    speed: str = ""
    scale: float = 1.0
    floor: float = 0.0
    writable: bool = True


@dataclass(frozen=True)
class Clamp:
    """PX4: parameter ``name`` may not exceed ``limit``; a set above it is echoed, then reverted to
    the limit with the STATUSTEXT ``text``."""

    name: str
    limit: str
    text: str


@dataclass(frozen=True)
class Timing:
    """What an autopilot's moves take beyond distance / speed (simulated s), as measured on its SITL
    build at the plan's speeds (take-offs and landings of 20 m and 200 m, 10 m waypoint legs;
    ``docs/autopilots.md``).  The executor expects them; the twin flies them with ``timing =
    "autopilot"`` (it holds still for each), else only the land detector (:meth:`ideal`)."""

    #: arming -> the earliest a take-off leaves the ground (the motors spool up; PX4's MISSION_START
    #: arms, so a take-off right after it waits for this long)
    spinup_s: float
    move_s: float  # a take-off climb or a waypoint leg: speeding up, slowing down, acceptance
    land_start_s: float  # a landing: its start -> descending at the landing speed
    land_complete_s: float  # touchdown -> NAV_LAND done (the land detector)
    ramp_share: float = 0.0  # of the take-off ramp's length (PX4's MPC_TKO_RAMP_T) a take-off loses

    def ideal(self) -> Timing:
        """The paper's moves (distance / speed, nothing more); what follows a touchdown is kept."""
        return Timing(spinup_s=0.0, move_s=0.0, land_start_s=0.0, land_complete_s=self.land_complete_s)

    def extra_s(self, kind: str, ramp_s: float = 0.0, since_arming_s: float = 0.0) -> float:
        """Beyond distance / speed for a move of ``kind`` (to its MISSION_ITEM_REACHED), s: "goto",
        "land" or "takeoff" (from the ground, ``since_arming_s`` s after arming, inf: long after;
        with a take-off ramp of ``ramp_s`` s)."""
        if kind == "takeoff":
            spool = self.spinup_s - since_arming_s if math.isfinite(since_arming_s) else 0.0
            return max(0.0, spool) + self.ramp_share * ramp_s + self.move_s
        if kind == "land":
            return self.land_start_s + self.land_complete_s
        return self.move_s


#: (MAV_CMD, param 1..4, only when NaN, the value read back)
ReadbackRule = tuple[int, int, bool, float]


@dataclass(frozen=True)
class Personality:
    """Every difference between the twin as PX4 and as ArduPilot (field docs in the two tables)."""

    name: str
    autopilot: int  # HEARTBEAT.autopilot (MAV_AUTOPILOT)
    modes: Mapping[str, Mode]
    boot_mode: str  # the mode at start
    mission_mode: str  # the mode that runs the mission
    hold_mode: str  # where the vehicle goes when the mission cannot go on
    takeoff_mode: str  # the mode of MAV_CMD_NAV_TAKEOFF
    takeoff_alt_above_home: bool  # COMMAND_LONG NAV_TAKEOFF's param7 is m above home (else m AMSL)
    after_takeoff_mode: str  # ... and once it reached the altitude
    land_mode: str  # the mode of MAV_CMD_NAV_LAND and of a failsafe landing
    rtl_mode: str
    mode_params: tuple[int, int | None]  # DO_SET_MODE: bit shift of param2 and param3 into custom_mode
    unknown_mode_result: int  # DO_SET_MODE's MAV_RESULT for a mode the autopilot does not have
    mission_mode_other: int  # MISSION_CURRENT.mission_mode outside the mission mode
    boot_status: int | None  # system_status of the first HEARTBEAT (None: STANDBY at once)
    active_in_air_only: bool  # system_status ACTIVE only in the air (else: whenever armed)
    unarmable_modes: frozenset[str]  # arming refused in these modes
    unarmable_text: str
    gps_fix: int  # GPS_RAW_INT.fix_type once ready
    ekf_status: bool  # sends EKF_STATUS_REPORT (flags 0x33f)
    capabilities: int  # AUTOPILOT_VERSION bits beyond the twin's common ones
    unknown_read_error: bool  # PARAM_REQUEST_READ of an unknown name / index: PARAM_ERROR (else silence)
    ftp_params: bool  # MAVLink FTP serves @PARAM/param.pck (and AUTOPILOT_VERSION claims FTP)
    takeoff_disarmed: int  # MAV_RESULT of NAV_TAKEOFF while disarmed (ACCEPTED: the takeoff mode, grounded)
    host_utc: bool  # SYSTEM_TIME's UTC is the host clock (else start UTC + simulated time)
    # mission protocol
    request_int: bool  # asks for items with MISSION_REQUEST_INT (else MISSION_REQUEST)
    home_slot: bool  # seq 0 is replaced by home; the mission flies from seq 1 (read back until a clear)
    current_before_start: int | None  # MISSION_CURRENT.seq after an upload until the mission runs or an
    # item is made current (None: the current item)
    upload_retry_s: float  # vehicle-clock s after which a missing item is asked for again
    upload_timeout_s: float  # vehicle-clock s without a wanted item after which an upload is given up
    upload_timeout_ack: int | None  # MISSION_ACK type sent when it is given up (None: none)
    upload_timeout_text: tuple[int, str]  # STATUSTEXT (severity, text) sent then
    out_of_sequence_ack: int | None  # MISSION_ACK type for an item other than the one asked for, before
    # asking again (None: only asked again)
    late_last_item_ack: int  # MISSION_ACK type for the last item arriving again after the upload ended
    delay_frames: frozenset[int] | None  # frames a NAV_DELAY may have (None: any)
    single_takeoff: bool  # a second NAV_TAKEOFF (or one at z = 0) makes the mission invalid
    invalid_text: str  # STATUSTEXT when a start finds no valid mission
    readback_frames: Mapping[int, int]  # frame stored -> frame read back
    readback_command_frames: Mapping[int, int]  # command -> frame read back
    readback_nan: float | None  # every NaN parameter reads back as this (None: kept)
    readback_rules: tuple[ReadbackRule, ...]
    readback_marks_current: bool  # the read-back's ``current`` marks the current item
    set_current_error: str  # STATUSTEXT for MISSION_SET_CURRENT out of range ("": none)
    do_set_current: bool  # MAV_CMD_DO_SET_MISSION_CURRENT supported (else UNSUPPORTED)
    # waiting
    time_of_day_delay: bool  # NAV_DELAY param1 <= 0 waits for hh:mm:ss of the vehicle UTC
    delay_text: bool  # STATUSTEXT "Delaying N sec" when a NAV_DELAY starts
    air_delay_sinks: bool  # an airborne NAV_DELAY descends at the descent speed
    # starting, arming, disarming
    start_arms: bool  # MISSION_START arms (and starts at param1)
    start_params_denied: bool  # MISSION_START with param1 / param2 != 0 is DENIED
    start_needs_takeoff: bool  # armed on the ground, the next nav item must be a NAV_TAKEOFF
    preflight_disarm: str  # param: s armed on the ground before the first take-off, then disarm
    ground_disarm: str  # param: s armed on the ground (any time), then disarm
    final_land_disarm: str  # param: s from the final NAV_LAND's landing to the disarm (<= 0: never)
    timing: Timing  # what moves take beyond distance / speed, as measured
    land_disarms: bool  # a NAV_LAND disarms unless the mission continues after it (see below)
    continue_param: str  # param whose ``continue_bit`` lets a NAV_LAND followed by a takeoff go on
    continue_bit: int
    final_land_reached: bool  # MISSION_ITEM_REACHED for a final NAV_LAND
    reached_last_of_instant: bool  # items done at the same instant: MISSION_ITEM_REACHED for the last only
    disarm_resets_mission: bool  # a disarm in the mission mode restarts the mission at its first item
    # parameters
    params: tuple[ParamSpec, ...]
    clamps: tuple[Clamp, ...]
    param_bytewise: bool  # integers travel as their bytes in the float (else by value, C cast)
    int_by_value_ignored: bool  # an integer parameter set with type REAL32 gets no answer
    read_by_name_index: int | None  # PARAM_VALUE.param_index when read by name (None: its index)
    unknown_param_text: bool  # STATUSTEXT when an unknown parameter is set
    climb_param: str  # speeds of the mission legs (m/s once scaled), set from the scenario
    descent_param: str
    level_param: str
    land_param: str  # NAV_LAND speed below ``land_alt_param``
    land_high_param: str  # NAV_LAND speed above it ("" or 0: the descent speed)
    land_alt_param: str
    takeoff_speed_param: str  # a NAV_TAKEOFF climbs at this speed ("": the climb speed)
    takeoff_ramp_param: str  # s over which a take-off's climb speed ramps up ("": none)
    # what a ground station flying by hand meets (MAVProxy, Mission Planner)
    data_streams: bool = False  # REQUEST_DATA_STREAM sets the rate of its stream group (else ignored)
    arm_text: str = "Armed"  # STATUSTEXT at arming
    land_disarm_text: str = "Landing detected, disarmed"  # STATUSTEXT at the disarm after a landing
    #: COMMAND_LONG NAV_TAKEOFF with finite param5 / param6 (lat / lon deg) far from the site (MAVProxy's
    #: ``takeoff``: 0, 0): ACCEPTED, the take-off mode, no climb
    far_takeoff_stays: bool = False
    disarm_leaves: frozenset[str] = frozenset()  # modes a disarm on the ground leaves for the hold mode

    @property
    def first_item(self) -> int:
        """The seq the mission flies from."""
        return 1 if self.home_slot else 0

    def mode_of(self, custom_mode: int) -> str | None:
        """The name of the mode with this custom_mode, or None."""
        for name, m in self.modes.items():
            if m.custom_mode == custom_mode:
                return name
        return None


def _ro(d: dict) -> Mapping:
    return MappingProxyType(d)


def _px4(main: int, sub: int = 0) -> int:
    return main << 16 | sub << 24


_PX4_AUTO = _AUTO | _GUIDED | _STABILIZE
_PX4_MANUAL = _MANUAL | _STABILIZE
_PX4_NAN_ZERO = (
    (NAV_TAKEOFF, (1, 2, 3)),
    (NAV_WAYPOINT, (3,)),
    (NAV_LOITER_TIME, (2, 4)),
    (NAV_LAND, (1, 2, 3)),
)
_NAN_ZERO_PX4 = tuple((cmd, k, True, 0.0) for cmd, ks in _PX4_NAN_ZERO for k in ks)

#: PX4 (SIH quadrotor, PX4 main 02e73e3)
PX4 = Personality(
    name="px4",
    autopilot=12,
    modes=_ro(
        {
            "AUTO.MISSION": Mode(_px4(4, 4), _PX4_AUTO, "mission"),
            "AUTO.LOITER": Mode(_px4(4, 3), _PX4_AUTO, "hold"),
            "AUTO.TAKEOFF": Mode(_px4(4, 2), _PX4_AUTO, "takeoff"),
            "AUTO.LAND": Mode(_px4(4, 6), _PX4_AUTO, "land"),
            "AUTO.RTL": Mode(_px4(4, 5), _PX4_AUTO, "rtl"),
            "POSCTL": Mode(_px4(3), _PX4_MANUAL, "hold"),
            "ALTCTL": Mode(_px4(2), _PX4_MANUAL, "hold"),
            "MANUAL": Mode(_px4(1), _PX4_MANUAL, "hold"),
            "STABILIZED": Mode(_px4(7), _PX4_MANUAL, "hold"),
        }
    ),
    boot_mode="AUTO.LOITER",
    mission_mode="AUTO.MISSION",
    hold_mode="AUTO.LOITER",
    takeoff_mode="AUTO.TAKEOFF",
    takeoff_alt_above_home=False,  # PX4 takes param7 as AMSL (commander's vehicle_command handling)
    after_takeoff_mode="AUTO.LOITER",
    land_mode="AUTO.LAND",
    rtl_mode="AUTO.RTL",
    mode_params=(16, 24),
    unknown_mode_result=3,  # UNSUPPORTED
    mission_mode_other=2,
    boot_status=None,
    active_in_air_only=False,
    unarmable_modes=frozenset(),
    unarmable_text="",
    gps_fix=3,
    ekf_status=False,
    capabilities=16,  # MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    unknown_read_error=True,  # PARAM_ERROR, error MAV_PARAM_ERROR_DOES_NOT_EXIST
    ftp_params=False,  # PX4's FTP has no parameter file: ground stations read PX4's by PARAM_REQUEST_LIST
    takeoff_disarmed=0,  # ACCEPTED: AUTO.TAKEOFF, still disarmed
    host_utc=True,
    request_int=True,
    home_slot=False,
    current_before_start=None,
    upload_retry_s=0.25,  # mavlink_mission: MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT
    upload_timeout_s=5.0,  # ... MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT
    upload_timeout_ack=None,
    upload_timeout_text=(2, "Operation timeout"),
    out_of_sequence_ack=None,
    late_last_item_ack=0,  # MAV_MISSION_ACCEPTED again (measured on the SITL build)
    delay_frames=frozenset({FRAME_MISSION}),
    single_takeoff=True,
    invalid_text="Mission start denied! No valid mission",
    readback_frames=_ro({FRAME_REL: FRAME_REL_INT, FRAME_GLOBAL: FRAME_GLOBAL_INT}),
    readback_command_frames=_ro({}),
    readback_nan=None,
    readback_rules=_NAN_ZERO_PX4,
    readback_marks_current=True,
    set_current_error="WPM: WP CURR CMD: Not in list",
    do_set_current=False,
    time_of_day_delay=False,
    delay_text=False,
    air_delay_sinks=True,
    start_arms=True,
    start_params_denied=False,
    start_needs_takeoff=False,
    preflight_disarm="COM_DISARM_PRFLT",
    ground_disarm="",
    final_land_disarm="COM_DISARM_LAND",
    timing=Timing(spinup_s=2.0, move_s=2.5, land_start_s=1.0, land_complete_s=3.7, ramp_share=0.5),
    land_disarms=False,
    continue_param="",
    continue_bit=0,
    final_land_reached=True,
    reached_last_of_instant=True,
    disarm_resets_mission=False,
    params=(
        ParamSpec("MIS_TAKEOFF_ALT", REAL32, 2.5),
        ParamSpec("SYS_FAILURE_EN", INT32, 1.0),
        ParamSpec("COM_DISARM_PRFLT", REAL32, 10.0),
        ParamSpec("COM_DISARM_LAND", REAL32, 2.0),
        ParamSpec("NAV_DLL_ACT", INT32, 0.0),
        ParamSpec("MPC_Z_VEL_MAX_UP", speed="v_up"),
        ParamSpec("MPC_Z_VEL_MAX_DN", speed="v_dn"),
        ParamSpec("MPC_Z_V_AUTO_UP", speed="v_up"),
        ParamSpec("MPC_Z_V_AUTO_DN", speed="v_dn"),
        ParamSpec("MPC_XY_VEL_MAX", speed="v_lv", floor=12.0),
        ParamSpec("MPC_XY_CRUISE", speed="v_lv"),
        ParamSpec("MPC_TKO_SPEED", speed="v_up"),
        ParamSpec("MPC_LAND_SPEED", speed="v_dn"),
        ParamSpec("MPC_LAND_ALT1", REAL32, 10.0),
        ParamSpec("MPC_XY_ERR_MAX", REAL32, 2.0),
        ParamSpec("MPC_TKO_RAMP_T", REAL32, 3.0),
    ),
    clamps=(
        Clamp("MPC_Z_V_AUTO_UP", "MPC_Z_VEL_MAX_UP", "Ascent speed has been constrained by max speed"),
        Clamp("MPC_Z_V_AUTO_DN", "MPC_Z_VEL_MAX_DN", "Descent speed has been constrained by max speed"),
        Clamp("MPC_XY_CRUISE", "MPC_XY_VEL_MAX", "Cruise speed has been constrained by max speed"),
    ),
    param_bytewise=True,
    int_by_value_ignored=True,
    read_by_name_index=None,
    unknown_param_text=True,
    climb_param="MPC_Z_V_AUTO_UP",
    descent_param="MPC_Z_V_AUTO_DN",
    level_param="MPC_XY_CRUISE",
    land_param="MPC_LAND_SPEED",
    land_high_param="",
    land_alt_param="MPC_LAND_ALT1",
    takeoff_speed_param="MPC_TKO_SPEED",
    takeoff_ramp_param="MPC_TKO_RAMP_T",
    arm_text="Armed by external command",  # PX4 SITL, arming by COMMAND_LONG
    land_disarm_text="Disarmed by landing",  # PX4 SITL, after "Landing detected" (RTL's landing)
    # PX4 SITL, armed, MAVProxy's ``takeoff 310`` (lat / lon 0, 0): no climb, AUTO.TAKEOFF until the
    # preflight auto-disarm, then AUTO.LOITER (with lat / lon NaN it climbs to param7 m AMSL)
    far_takeoff_stays=True,
    # PX4 SITL: that take-off ends at the preflight auto-disarm, RTL at the landing's disarm, in AUTO.LOITER
    disarm_leaves=frozenset({"AUTO.TAKEOFF", "AUTO.RTL"}),
)

_AP_GUIDED = _MANUAL | _STABILIZE | _GUIDED
_AP_MANUAL = _MANUAL | _STABILIZE

#: ArduCopter (ArduPilot master 9070097, quad)
ARDUPILOT = Personality(
    name="ardupilot",
    autopilot=3,
    modes=_ro(
        {
            "STABILIZE": Mode(0, _AP_MANUAL, "hold"),
            "ALT_HOLD": Mode(2, _AP_MANUAL, "hold"),
            "AUTO": Mode(3, _AP_GUIDED, "mission"),
            "GUIDED": Mode(4, _AP_GUIDED, "hold"),
            "LOITER": Mode(5, _AP_GUIDED, "hold"),
            "RTL": Mode(6, _AP_GUIDED, "rtl"),
            "LAND": Mode(9, _AP_GUIDED, "land"),
            "BRAKE": Mode(17, _AP_GUIDED, "hold"),
        }
    ),
    boot_mode="STABILIZE",
    mission_mode="AUTO",
    hold_mode="BRAKE",
    takeoff_mode="GUIDED",
    takeoff_alt_above_home=True,  # ArduCopter SITL: 'takeoff 20' climbs to 20 m above home
    after_takeoff_mode="GUIDED",
    land_mode="LAND",
    rtl_mode="RTL",
    mode_params=(0, None),
    unknown_mode_result=4,  # FAILED
    mission_mode_other=0,
    boot_status=BOOT,
    active_in_air_only=True,
    unarmable_modes=frozenset({"AUTO"}),
    unarmable_text="Arm: AUTO mode not armable",
    gps_fix=6,
    ekf_status=True,
    capabilities=32,  # MAV_PROTOCOL_CAPABILITY_FTP; no parameter encoding bit (its C cast is implied)
    unknown_read_error=False,
    ftp_params=True,
    takeoff_disarmed=4,  # FAILED, no STATUSTEXT
    host_utc=False,
    request_int=False,
    home_slot=True,
    current_before_start=0,
    upload_retry_s=1.0,  # MissionItemProtocol: 1 s without the item asked for
    upload_timeout_s=8.0,  # ... upload_timeout_ms
    upload_timeout_ack=15,  # MAV_MISSION_OPERATION_CANCELLED
    upload_timeout_text=(4, "Mission upload timeout"),
    out_of_sequence_ack=13,  # MAV_MISSION_INVALID_SEQUENCE
    late_last_item_ack=1,  # MAV_MISSION_ERROR: no upload is in progress (measured on the SITL build)
    delay_frames=None,
    single_takeoff=False,
    invalid_text="",
    readback_frames=_ro(
        {FRAME_REL_INT: FRAME_REL, FRAME_GLOBAL_INT: FRAME_GLOBAL, FRAME_MISSION: FRAME_GLOBAL}
    ),
    readback_command_frames=_ro({NAV_DELAY: FRAME_GLOBAL}),
    readback_nan=0.0,
    readback_rules=(
        (NAV_LAND, 4, False, 1.0),  # 0 and NaN alike read back as 1 (SITL)
        (NAV_WAYPOINT, 2, False, 0.0),
        (NAV_LOITER_TIME, 3, False, 1.0),
    ),
    readback_marks_current=False,
    set_current_error="",
    do_set_current=True,
    time_of_day_delay=True,
    delay_text=True,
    air_delay_sinks=False,
    start_arms=False,
    start_params_denied=True,
    start_needs_takeoff=True,
    preflight_disarm="",
    ground_disarm="DISARM_DELAY",
    final_land_disarm="",
    timing=Timing(spinup_s=3.4, move_s=4.0, land_start_s=2.2, land_complete_s=2.0),
    land_disarms=True,
    continue_param="MIS_OPTIONS",
    continue_bit=4,
    final_land_reached=False,
    reached_last_of_instant=False,
    disarm_resets_mission=True,
    params=(
        ParamSpec("DISARM_DELAY", INT8, 10.0),
        ParamSpec("MIS_OPTIONS", INT16, 0.0),
        ParamSpec("WPNAV_SPEED", speed="v_lv", scale=100.0),
        ParamSpec("WPNAV_SPEED_UP", speed="v_up", scale=100.0),
        ParamSpec("WPNAV_SPEED_DN", speed="v_dn", scale=100.0),
        ParamSpec("WPNAV_ACCEL_Z", REAL32, 100.0, scale=100.0),
        ParamSpec("LAND_SPEED", INT16, speed="v_dn", scale=100.0),
        ParamSpec("LAND_SPEED_HIGH", INT16, 0.0, scale=100.0),
        ParamSpec("LAND_ALT_LOW", INT16, 1000.0, scale=100.0),
    ),
    clamps=(),
    param_bytewise=False,
    int_by_value_ignored=False,
    read_by_name_index=65535,
    unknown_param_text=False,
    climb_param="WPNAV_SPEED_UP",
    descent_param="WPNAV_SPEED_DN",
    level_param="WPNAV_SPEED",
    land_param="LAND_SPEED",
    land_high_param="LAND_SPEED_HIGH",
    land_alt_param="LAND_ALT_LOW",
    takeoff_speed_param="",
    takeoff_ramp_param="",
    data_streams=True,  # GCS_MAVLINK::handle_request_data_stream: SRx_ rates, Hz of the vehicle's clock
    arm_text="Arming motors",  # ArduCopter SITL, arming by MAVProxy's "arm throttle"
    land_disarm_text="Disarming motors",  # ArduCopter SITL, RTL's landing
)

PERSONALITIES: Mapping[str, Personality] = _ro({p.name: p for p in (PX4, ARDUPILOT)})
DEFAULT = PX4


def personality(name: str | Personality) -> Personality:
    """The personality called ``name`` (``px4`` or ``ardupilot``); UavTwinError otherwise."""
    if isinstance(name, Personality):
        return name
    p = PERSONALITIES.get(str(name).strip().lower())
    if p is None:
        raise UavTwinError(f"--autopilot: expected one of {', '.join(PERSONALITIES)}, got {name!r}")
    return p
