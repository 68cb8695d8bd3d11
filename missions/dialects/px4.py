"""PX4 (MAV_AUTOPILOT_PX4): the table of its differences, as observed on PX4 SITL (SIH quadrotor,
PX4 main 02e73e3; ``docs/autopilots.md``).

- seq 0 is a real item; NAV_DELAY is accepted only in MAV_FRAME_MISSION (in another frame the whole
  upload gets MAV_MISSION_UNSUPPORTED) and only its seconds form works (the time of day completes at
  once); in the air a NAV_DELAY sinks (about 1.5 m/s) where NAV_LOITER_TIME holds altitude.
- A second NAV_TAKEOFF makes the whole mission invalid (accepted, then MISSION_START is denied): after
  a landing inside the mission, a NAV_WAYPOINT takes off again by itself.
- SYSTEM_TIME's UTC follows the host clock; time_boot_ms and every timer run on simulated time.
- MISSION_START(0, n - 1) arms and switches to AUTO.MISSION (and is denied for a moment right after an
  upload: the executor asks again); MISSION_SET_CURRENT moves the current item (no ack: MISSION_CURRENT
  says so), MAV_CMD_DO_SET_MISSION_CURRENT is unsupported.
- A ground NAV_DELAY right after the start is cut short by the preflight auto-disarm unless
  COM_DISARM_PRFLT = -1; a landing inside the mission does not disarm.
- MPC_Z_V_AUTO_UP/DN are clamped to MPC_Z_VEL_MAX_UP/DN (raise those first), MPC_XY_CRUISE to
  MPC_XY_VEL_MAX; integer parameters travel bytewise.
- The trajectory generator slows its setpoint whenever the position estimate lags it, by the lag over
  MPC_XY_ERR_MAX (2 m by default); SIH's altitude estimate jumps by up to 1.7 m, so with the default a
  300 -> 1400 m climb at MPC_Z_V_AUTO_UP = 4 m/s averaged 3.65 m/s (setpoint and estimate alike);
  with 8 m 3.86 m/s, 20 m 3.91 m/s, 50 m 3.99 m/s (take-off and descent alike).
- A take-off ramps its climb speed up over MPC_TKO_RAMP_T (3 s); 1 s saves about 1.5 s per take-off.
  What no parameter removes, and the expected reach times therefore include (``timing``, the twin's
  PX4 personality's): no take-off leaves the ground sooner than about 2 s after arming (MISSION_START
  arms), 2.5 s of settling after a take-off or waypoint leg, 1 s before a landing descends and 3.7 s
  from touching down to "landed" (the land detector), the NAV_LAND's MISSION_ITEM_REACHED.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uav_twin.missions.dialects.base import BOOT, SECONDS, Dialect, Param
from uav_twin.twin.emulator import personality
from uav_twin.twin.model.scenario import Scenario

M = mavlink

MODES = {
    (1, 0): "MANUAL",
    (2, 0): "ALTCTL",
    (3, 0): "POSCTL",
    (4, 1): "AUTO.READY",
    (4, 2): "AUTO.TAKEOFF",
    (4, 3): "AUTO.LOITER",
    (4, 4): "AUTO.MISSION",
    (4, 5): "AUTO.RTL",
    (4, 6): "AUTO.LAND",
    (4, 8): "AUTO.FOLLOW",
    (4, 9): "AUTO.PRECLAND",
    (5, 0): "ACRO",
    (6, 0): "OFFBOARD",
    (7, 0): "STABILIZED",
}


def mode_name(custom_mode: int) -> str:
    """PX4's custom_mode (main mode << 16 | sub mode << 24) as PX4 names it."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return MODES.get((main, sub)) or MODES.get((main, 0)) or f"mode {main}.{sub}"


#: MPC_XY_ERR_MAX, m: the lag behind the trajectory setpoint at which PX4 stops it (see above)
TRAJECTORY_ERR_MAX_M = 50.0
#: MPC_TKO_RAMP_T, s: over how long a take-off's climb speed ramps up
TAKEOFF_RAMP_S = 1.0


def params(s: Scenario) -> tuple[Param, ...]:
    """No preflight auto-disarm during a ground wait; the plan's climb, descent and level speeds (the
    limits first, so the speeds are not clamped); take-off and landing at the plan's vertical speeds;
    a trajectory generator that does not slow down for a jittery position estimate; a short take-off
    ramp."""
    a = s.airframe
    return (
        Param("COM_DISARM_PRFLT", -1.0),
        Param("MPC_Z_VEL_MAX_UP", a.v_up),
        Param("MPC_Z_VEL_MAX_DN", a.v_dn),
        Param("MPC_XY_VEL_MAX", max(12.0, a.v_lv)),
        Param("MPC_Z_V_AUTO_UP", a.v_up),
        Param("MPC_Z_V_AUTO_DN", a.v_dn),
        Param("MPC_XY_CRUISE", a.v_lv),
        Param("MPC_TKO_SPEED", a.v_up),
        Param("MPC_LAND_SPEED", a.v_dn),
        Param("MPC_XY_ERR_MAX", TRAJECTORY_ERR_MAX_M),
        Param("MPC_TKO_RAMP_T", TAKEOFF_RAMP_S),
    )


def ready(state: dict) -> bool:
    """HEARTBEAT system_status STANDBY (its preflight checks pass), a 3D fix and a home."""
    return (
        state.get("system_status") == M.MAV_STATE_STANDBY
        and state.get("fix", 0) >= 3
        and state.get("home", False)
    )


#: what the executor asks for, Hz of simulated time; the high-rate defaults of PX4's onboard link
#: (about 370 messages per simulated second) are turned off
STREAMS = (
    (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 2.0),
    (M.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0),
    (M.MAVLINK_MSG_ID_SYS_STATUS, 0.5),
    (M.MAVLINK_MSG_ID_BATTERY_STATUS, 0.2),
    (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1.0),
    (M.MAVLINK_MSG_ID_HOME_POSITION, 0.1),
    (M.MAVLINK_MSG_ID_GPS_RAW_INT, 0.2),
    (M.MAVLINK_MSG_ID_ATTITUDE, 1.0),
    (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 0.0),
    (M.MAVLINK_MSG_ID_HIGHRES_IMU, 0.0),
    (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 0.0),
    (M.MAVLINK_MSG_ID_ODOMETRY, 0.0),
    (M.MAVLINK_MSG_ID_ALTITUDE, 0.0),
    (M.MAVLINK_MSG_ID_ATTITUDE_TARGET, 0.0),
    (M.MAVLINK_MSG_ID_DISTANCE_SENSOR, 0.0),
    (M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 0.0),
    (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 0.0),
    (M.MAVLINK_MSG_ID_VFR_HUD, 0.0),
    (M.MAVLINK_MSG_ID_TIMESYNC, 0.0),
    (M.MAVLINK_MSG_ID_ESTIMATOR_STATUS, 0.0),
    (M.MAVLINK_MSG_ID_SCALED_PRESSURE, 0.0),
    (M.MAVLINK_MSG_ID_VIBRATION, 0.0),
    (M.MAVLINK_MSG_ID_PING, 0.0),
    (M.MAVLINK_MSG_ID_OPEN_DRONE_ID_LOCATION, 0.0),
    (M.MAVLINK_MSG_ID_OPEN_DRONE_ID_SYSTEM, 0.0),
)

PX4 = Dialect(
    name="px4",
    autopilot=M.MAV_AUTOPILOT_PX4,
    home_slot=False,
    wait=SECONDS,
    wait_frame=M.MAV_FRAME_MISSION,
    air_wait=M.MAV_CMD_NAV_LOITER_TIME,
    retakeoff=M.MAV_CMD_NAV_WAYPOINT,
    clock=BOOT,
    gate_hours=True,
    arm_first=False,
    arm_mode=None,
    start_last_item=True,
    param_bytewise=True,
    params=params,
    readback_frames={M.MAV_FRAME_GLOBAL_RELATIVE_ALT: M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0: 5},
    nan_reads_zero=True,
    mode_name=mode_name,
    hold_mode=(float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), 4.0, 3.0),
    streams=STREAMS,
    ready=ready,
    timing=personality.PX4.timing,
    takeoff_ramp_s=TAKEOFF_RAMP_S,
)
