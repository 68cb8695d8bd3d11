"""Telemetry of one vehicle: the frames it sends about itself, and the queue they go out in.

:class:`Telemetry` holds the vehicle's message builders (:mod:`twin.emulator.link.messages`: system,
position and power messages), the streams it has (:data:`~twin.emulator.link.messages.STREAMS`, plus
EKF_STATUS_REPORT for personalities with ``ekf_status``), and the queue of frames that go out with the
link's next datagram: protocol answers, STATUSTEXTs and the vehicle's mission events
(:meth:`Telemetry.flush_events`).  When each stream is due is
:class:`twin.emulator.link.streams.StreamScheduler`'s.
"""

from __future__ import annotations

from typing import Any

from uav_twin.twin.emulator.clock import SimClock
from uav_twin.twin.emulator.link.messages import (
    EKF_STATUS_REPORT,
    STREAMS,
    PositionMessages,
    PowerMessages,
    SystemMessages,
)
from uav_twin.twin.emulator.mavcodec import ENC, FrameWriter
from uav_twin.twin.emulator.vehicle import Vehicle
from uav_twin.twin.model.geo import LocalFrame


class Telemetry:
    """The frames one vehicle sends about itself, all from the link's :class:`FrameWriter`.

    ``queue`` holds the frames that go out with the link's next datagram (protocol answers,
    STATUSTEXTs, mission events); :meth:`take` empties it.  Every builder reads the vehicle's
    state as it is now (the fleet brings it to the clock's time first): ``system``, ``position``
    and ``power`` are the builders by group.
    """

    def __init__(self, vehicle: Vehicle, writer: FrameWriter, clock: SimClock, frame: LocalFrame):
        self.v = vehicle
        self.w = writer
        self.system = SystemMessages(vehicle, writer, clock)
        self.position = PositionMessages(vehicle, writer, frame, self.system.utc_us)
        self.power = PowerMessages(vehicle, writer)
        self.queue: list[bytes] = []
        self.streams = dict(STREAMS)  # msgid -> builder name of the streams this vehicle has
        if vehicle.p.ekf_status:
            self.streams[EKF_STATUS_REPORT] = "ekf_status_report"
        sy, pos, pw = self.system, self.position, self.power
        self._builders = {
            "sys_status": pw.sys_status,
            "system_time": sy.system_time,
            "attitude": pos.attitude,
            "global_position_int": pos.global_position_int,
            "mission_current": sy.mission_current,
            "battery_status": pw.battery_status,
            "home_position": pos.home_position,
            "extended_sys_state": pos.extended_sys_state,
            "autopilot_version": sy.autopilot_version,
            "gps_raw_int": pos.gps_raw_int,
            "ekf_status_report": sy.ekf_status_report,
        }

    # ------------------------------------------------------------------ the queue
    def take(self) -> list[bytes]:
        """The queued frames, in order; the queue is empty afterwards."""
        frames = self.queue
        self.queue = []
        return frames

    def reply(self, name: str, *args: Any) -> None:
        """Queue one frame of message ``name`` (a :data:`~twin.emulator.mavcodec.ENC` key) with ``args``."""
        self.queue.append(self.w.frame(ENC[name], *args))

    def say(self, severity: int, text: str) -> None:
        """Queue a :meth:`statustext`."""
        self.queue.append(self.statustext(severity, text))

    def flush_events(self) -> None:
        """Turn the vehicle's outbox (texts, current item, item reached) into queued frames, after a
        SYSTEM_TIME of their instant for the mission events; a mode or arming change also gets a
        HEARTBEAT at once (the regular ones are 2 Hz of wall time, which
        is many simulated seconds at a high speed)."""
        v = self.v
        if (v.mode, v.armed) != self.system.hb_key:
            self.queue.append(self.heartbeat())
        if not v.outbox:
            return
        out = self.queue
        if any(ev[0] in ("reached", "current") for ev in v.outbox):
            out.append(self.system.system_time())  # the instant of the events (they carry no time)
        for ev in v.outbox:
            kind = ev[0]
            if kind == "text":
                out.append(self.statustext(ev[1], ev[2]))
            elif kind == "current":
                out.append(self.system.mission_current())
            elif kind == "reached":
                out.append(self.w.frame(ENC["mission_item_reached"], ev[1]))
            elif kind == "battery":  # a battery fault: its capacity and state, at once
                out.append(self.power.battery_capacity())
                out.append(self.power.battery_status())
        v.outbox.clear()

    # ------------------------------------------------------------------ one message, one sample
    def heartbeat(self) -> bytes:
        """A HEARTBEAT of the vehicle now (:meth:`~.messages.SystemMessages.heartbeat`)."""
        return self.system.heartbeat()

    def statustext(self, severity: int, text: str) -> bytes:
        """A STATUSTEXT frame (:meth:`~.messages.SystemMessages.statustext`)."""
        return self.system.statustext(severity, text)

    def build(self, name: str) -> bytes:
        """One frame of message ``name`` (a :data:`STREAMS` name but ``named_values``, or
        ``autopilot_version``)."""
        return self._builders[name]()

    def stream(self, msgid: int, asked: bool = False) -> list[bytes]:
        """The frames of one sample of stream ``msgid`` (five for the named values; ``asked``: a
        request's answer, which also holds BATT_CAP)."""
        name = self.streams[msgid]
        if name == "named_values":
            return ([self.power.battery_capacity()] if asked else []) + self.power.named_values()
        return [self._builders[name]()]
