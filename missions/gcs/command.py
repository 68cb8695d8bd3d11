"""The command protocol: COMMAND_LONG -> COMMAND_ACK (IN_PROGRESS extends the wait; the retry count
goes in ``confirmation``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uav_twin.missions.gcs.link import GCS_SYSID
from uav_twin.missions.gcs.transaction import Transaction


@dataclass
class Command(Transaction):
    command: int = 0
    params: tuple[float, ...] = (0.0,) * 7
    result: int | None = None
    adaptive_timeout = False  # a vehicle may act before it acknowledges (arming, a mode change)

    def start(self) -> None:
        self.resend()
        self._arm()

    def resend(self) -> None:
        p = (tuple(self.params) + (0.0,) * 7)[:7]
        self.link.send(
            mavlink.MAVLink_command_long_message(
                self.link.sysid, self.link.compid, self.command, min(self._tries, 255), *p
            )
        )

    def on_message(self, msg: Any) -> None:
        if msg.get_type() == "COMMAND_ACK" and msg.command == self.command and _for_us(msg):
            if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
                self._arm()
                return
            self._answered(rearm=False)
            self.result = msg.result
            if msg.result == mavlink.MAV_RESULT_ACCEPTED:
                self.done = True
            else:
                name = mavlink.enums["MAV_RESULT"].get(msg.result)
                self.fail(f"command {self.command} refused: {name.name if name else msg.result}")

    def retry_stage(self) -> str:
        name = mavlink.enums["MAV_CMD"].get(self.command)
        return f"command {name.name if name else self.command}"

    def timeout_reason(self) -> str:
        return f"command {self.command} not acknowledged ({self.retries_text()})"


def _for_us(ack: Any) -> bool:
    """A COMMAND_ACK for this ground station (or for anyone): not one for another ground station on the
    vehicle's link (``--gcs-control`` passes another's commands on)."""
    return getattr(ack, "target_system", 0) in (0, GCS_SYSID)
