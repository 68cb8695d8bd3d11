"""ArduPilot (MAV_AUTOPILOT_ARDUPILOTMEGA, ArduCopter): the table of its differences, as observed on
ArduCopter SITL (master 9070097; ``docs/autopilots.md``).

- seq 0 is the vehicle's home, whatever is sent there; the mission flies from seq 1.
- NAV_DELAY param1 = -1 waits for hh:mm:ss of the vehicle's UTC (1 s resolution), on the ground and in
  the air, where it holds position and altitude; a time already passed waits for the next day.  The
  vehicle's UTC is its start time (``--start-time``, else the host's) plus simulated time.
- MISSION_START with a first/last item is DENIED, MISSION_START(0, 0) starts from the current item and
  does not arm: the vehicle is armed in GUIDED first (arming in AUTO is refused by default).
- Armed on the ground in AUTO it disarms after DISARM_DELAY and the mission resets; a landing inside the
  mission disarms unless MIS_OPTIONS bit 2 (ContinueAfterLand) is set and the next item is a
  NAV_TAKEOFF: both DISARM_DELAY = 0 and MIS_OPTIONS bit 2 are needed.  A final NAV_LAND sends no
  MISSION_ITEM_REACHED (the vehicle disarms and the mission resets to item 1).
- Read-back: frame 6 comes back as 3, a NAV_DELAY as frame 0, NaN parameters as 0, NAV_LAND's param4
  as 1 whatever was sent (a NAV_WAYPOINT's acceptance radius as 0, NAV_LOITER_TIME's param3 as 1);
  parameters travel by value (C cast); the upload is asked for with MISSION_REQUEST.
- WPNAV_SPEED_UP / WPNAV_SPEED_DN / WPNAV_SPEED (cm/s) are the climb, descent and level speeds of AUTO;
  NAV_LAND descends at LAND_SPEED_HIGH (0: WPNAV_SPEED_DN) down to LAND_ALT_LOW, then at LAND_SPEED.
- Beyond distance / speed (``timing``, the twin's ArduPilot personality's; the expected reach times
  include it): no take-off leaves the ground sooner than about 3.4 s after arming, 4 s of speeding
  up and slowing down per take-off or waypoint leg (WPNAV_ACCEL_Z 1 m/s^2), 2.2 s more per landing
  descent, 2 s from touchdown to landed.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uav_twin.missions.dialects.base import TIME_OF_DAY, UTC, Dialect, Param
from uav_twin.twin.emulator import personality
from uav_twin.twin.model.scenario import Scenario

M = mavlink
_INT8, _INT16 = M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_INT16

#: ArduCopter flight modes (custom_mode)
MODES = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    16: "POSHOLD",
    17: "BRAKE",
    21: "SMART_RTL",
}
GUIDED, AUTO = 4, 3
#: EKF_STATUS_REPORT flags an ArduCopter needs to fly a mission (attitude, velocities, positions)
EKF_OK = 0x33F
MIS_OPTIONS_CONTINUE_AFTER_LAND = 4


def mode_name(custom_mode: int) -> str:
    """ArduCopter's custom_mode as ArduCopter names it."""
    return MODES.get(custom_mode, f"mode {custom_mode}")


def params(s: Scenario) -> tuple[Param, ...]:
    """No auto-disarm on the ground, landings inside the mission go on; the plan's climb, descent and
    level speeds; NAV_LAND at the descent speed down to 1 m (then 2 m/s); a quick vertical start."""
    a = s.airframe
    return (
        Param("DISARM_DELAY", 0, _INT8),
        Param("MIS_OPTIONS", MIS_OPTIONS_CONTINUE_AFTER_LAND, _INT16),
        Param("WPNAV_SPEED_UP", a.v_up * 100.0),
        Param("WPNAV_SPEED_DN", a.v_dn * 100.0),
        Param("WPNAV_SPEED", a.v_lv * 100.0),
        Param("WPNAV_ACCEL_Z", 300.0),
        Param("LAND_SPEED_HIGH", a.v_dn * 100.0, _INT16),
        Param("LAND_ALT_LOW", 100.0, _INT16),
        Param("LAND_SPEED", 200.0, _INT16),
    )


def ready(state: dict) -> bool:
    """The EKF uses GPS for position (its flags 0x33f) and a 3D fix."""
    return (state.get("ekf_flags", 0) & EKF_OK) == EKF_OK and state.get("fix", 0) >= 3


#: what the executor asks for, Hz of simulated time (ArduPilot streams nothing until asked)
STREAMS = (
    (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 2.0),
    (M.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0),
    (M.MAVLINK_MSG_ID_SYS_STATUS, 0.5),
    (M.MAVLINK_MSG_ID_BATTERY_STATUS, 0.2),
    (M.MAVLINK_MSG_ID_MISSION_CURRENT, 1.0),
    (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1.0),
    (M.MAVLINK_MSG_ID_HOME_POSITION, 0.1),
    (M.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 0.5),
    (M.MAVLINK_MSG_ID_GPS_RAW_INT, 0.5),
    (M.MAVLINK_MSG_ID_ATTITUDE, 1.0),
)

READY_STREAMS = (
    (M.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 1.0),
    (M.MAVLINK_MSG_ID_GPS_RAW_INT, 1.0),
    (M.MAVLINK_MSG_ID_SYS_STATUS, 1.0),
    (M.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0),
    (M.MAVLINK_MSG_ID_HOME_POSITION, 0.2),
    (M.MAVLINK_MSG_ID_MISSION_CURRENT, 1.0),
)

ARDUPILOT = Dialect(
    name="ardupilot",
    autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA,
    home_slot=True,
    wait=TIME_OF_DAY,
    wait_frame=M.MAV_FRAME_MISSION,
    air_wait=M.MAV_CMD_NAV_DELAY,
    retakeoff=M.MAV_CMD_NAV_TAKEOFF,
    clock=UTC,
    gate_hours=False,
    arm_first=True,
    arm_mode=(float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(GUIDED), 0.0),
    start_last_item=False,
    param_bytewise=False,
    params=params,
    readback_frames={
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        M.MAV_FRAME_MISSION: M.MAV_FRAME_GLOBAL,
    },
    nan_reads_zero=True,
    readback_params={
        (M.MAV_CMD_NAV_LAND, 4): 1.0,
        (M.MAV_CMD_NAV_WAYPOINT, 2): 0.0,  # the acceptance radius
        (M.MAV_CMD_NAV_LOITER_TIME, 3): 1.0,
    },
    mode_name=mode_name,
    # LOITER and ALT_HOLD follow the (absent) RC throttle and sink: GUIDED holds where it is
    hold_mode=(float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(GUIDED), 0.0),
    streams=STREAMS,
    ready_streams=READY_STREAMS,
    ready=ready,
    timing=personality.ARDUPILOT.timing,
)
