"""The ground station: many vehicles at once, on one thread, one module per protocol.

Each vehicle is a UDP endpoint that we *listen* on (vehicle ``i`` sends to ``127.0.0.1:base_port + i``,
14550 passed over; we answer to whatever address it sent from): :mod:`.link`. One ``select`` loop reads
every socket, decodes with generated per-type decoders (:mod:`.codec`) and hands messages to the caller
and to the link's open transaction (:mod:`.station`). Transactions are non-blocking state machines with
a step timeout and retries (:mod:`.transaction`): the protocols' recommended defaults (1500 ms, 5
retries) until the link has measured its round trip and loss, then srtt + 4 rttvar (at least 200 ms, at
most the default) and as many retries as that loss needs (commands keep the default timeout): the
mission protocol (:mod:`.mission`, whose uploads restart as a whole with backoff until a deadline from
the mission's size and the link's measurements), commands (:mod:`.command`) and parameters
(:mod:`.params`)."""

from uav_twin.missions.gcs.codec import MSG_TYPES, Msg, MsgType, SeqGaps, decode_datagram, msg_type
from uav_twin.missions.gcs.command import Command
from uav_twin.missions.gcs.link import (
    GCS_COMPID,
    GCS_SYSID,
    PROTOCOL_RETRIES,
    PROTOCOL_TIMEOUT_S,
    Link,
    LinkError,
    mavlink,
    open_link,
    parse_url,
)
from uav_twin.missions.gcs.mission import (
    Download,
    Upload,
    item_from_msg,
    item_msg,
    mission_deadline_s,
    restart_backoff_s,
    restart_wait_s,
    upload_and_verify,
)
from uav_twin.missions.gcs.params import ParamRead, ParamSet, decode_param, encode_param
from uav_twin.missions.gcs.station import GroundStation
from uav_twin.missions.gcs.transaction import Pause, Transaction

__all__ = [
    "GCS_COMPID",
    "GCS_SYSID",
    "MSG_TYPES",
    "PROTOCOL_RETRIES",
    "PROTOCOL_TIMEOUT_S",
    "Command",
    "Download",
    "GroundStation",
    "Link",
    "LinkError",
    "Msg",
    "MsgType",
    "ParamRead",
    "ParamSet",
    "Pause",
    "SeqGaps",
    "Transaction",
    "Upload",
    "decode_datagram",
    "decode_param",
    "encode_param",
    "item_from_msg",
    "item_msg",
    "mavlink",
    "mission_deadline_s",
    "msg_type",
    "open_link",
    "parse_url",
    "restart_backoff_s",
    "restart_wait_s",
    "upload_and_verify",
]
