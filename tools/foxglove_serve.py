"""The Foxglove server of a replay (``uav-twin replay --serve``): a run's MCAP log streamed through the
foxglove SDK's WebSocket server at a chosen simulated speed (:func:`serve`).

Every channel of the log is advertised at once; playback waits for the first client to subscribe (so a
viewer opened after the server sees the day from its start) and, with ``loop``, starts over at the
end.  Clients of both subprotocol names (``foxglove.sdk.v1``, ``foxglove.websocket.v1``) connect,
through :class:`tools.foxglove_bridge.SubprotocolBridge`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uav_twin.missions.mcaplog import LogReader
from uav_twin.tools.foxglove_bridge import SubprotocolBridge
from uav_twin.twin.model.errors import UavTwinError

SETTLE_S = 0.5  # wall s after the first subscription for the client's other subscriptions


def log_channels(path: str | Path) -> dict[int, tuple[str, str, str, bytes, str]]:
    """Every channel of the log ({id: (topic, schema name, schema encoding, schema, message
    encoding)}): from its summary, or from one pass over a log cut short (a killed run)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
    except Exception:
        summary = None
    if summary is not None and summary.channels:
        out = {}
        for cid, ch in summary.channels.items():
            sc = summary.schemas.get(ch.schema_id)
            out[cid] = (ch.topic, sc.name if sc else "", sc.encoding if sc else "", sc.data if sc else b"",
                        ch.message_encoding)  # fmt: skip
        return out
    reader = LogReader(path)
    for _ in reader.records():
        pass
    return reader.channels


def _first_subscriber() -> Any:
    """The SDK server's listener whose ``subscribed`` is set when a client first subscribes."""
    from foxglove.websocket import ServerListener

    class FirstSubscriber(ServerListener):
        def __init__(self) -> None:
            self.subscribed = threading.Event()

        def on_subscribe(self, client: Any, channel: Any) -> None:
            self.subscribed.set()

    return FirstSubscriber()


def serve(
    path: str | Path,
    speed: float = 60.0,
    host: str = "127.0.0.1",
    port: int = 8765,
    loop: bool = False,
    max_wall_s: float | None = None,
    linger: bool = False,
    on_ready: Callable[[int], None] | None = None,
) -> int:
    """Stream the log through the foxglove SDK WebSocket server at ``speed`` simulated seconds per wall
    second, from the first client's subscription on; returns the messages sent.  ``loop``: start over at
    the end; ``linger``: keep the server up after the end (until Ctrl-C); ``max_wall_s``: stop after
    this long whatever happens; ``on_ready(port)``: called once clients can connect."""
    import foxglove

    chans = log_channels(path)
    if not chans:
        raise UavTwinError(f"{path}: no channels to stream (not a uav-twin log?)")
    ctx = foxglove.Context()
    listener = _first_subscriber()
    inner = foxglove.start_server(
        name="uav-twin replay", host="127.0.0.1", port=0, context=ctx, server_listener=listener
    )
    try:
        bridge = SubprotocolBridge(host, port, inner.port)
    except OSError as err:
        inner.stop()
        raise UavTwinError(f"--serve: cannot listen on {host}:{port} ({err.strerror or err})") from None
    channels = {}
    for cid, (topic, sname, senc, sdata, menc) in chans.items():
        schema = foxglove.Schema(name=sname, encoding=senc, data=sdata) if sname else None
        channels[cid] = foxglove.Channel(topic, schema=schema, message_encoding=menc, context=ctx)
    wall0 = time.monotonic()

    def out_of_time() -> bool:
        return max_wall_s is not None and time.monotonic() - wall0 > max_wall_s

    try:
        if on_ready is not None:
            on_ready(bridge.port)
        while not listener.subscribed.wait(0.25):
            if out_of_time():
                return 0
        time.sleep(SETTLE_S)
        sent = _stream(path, channels, speed, loop, out_of_time)
        while linger and not out_of_time():
            time.sleep(0.25)
    finally:
        bridge.stop()
        inner.stop()
    return sent


def _stream(path, channels: dict[int, Any], speed: float, loop: bool, out_of_time) -> int:
    """The log's messages on their channels at ``speed``, once or (``loop``) over and over (the plan's
    own topics, stamped ahead of the day, at once)."""
    ahead = {cid for cid, ch in channels.items() if ch.topic().startswith("/plan/")}
    sent = 0
    while True:
        reader = LogReader(path)  # streamed, not loaded: a day is millions of messages
        start_wall = start_t = None
        for cid, t_ns, data in reader.records():
            ch = channels.get(cid)
            if cid in ahead:  # the plan's hour ends, known from the start: sent at once
                ch.log(data, log_time=t_ns)
                sent += 1
                continue
            if start_wall is None:
                start_wall, start_t = time.monotonic(), t_ns
            due = start_wall + (t_ns - start_t) / 1e9 / speed
            while (wait := due - time.monotonic()) > 0:
                time.sleep(min(wait, 0.25))
                if out_of_time():
                    return sent
            if ch is not None:
                ch.log(data, log_time=t_ns)
                sent += 1
            if sent & 1023 == 0 and out_of_time():
                return sent
        if sent == 0:
            raise UavTwinError(f"{path}: no messages to stream")
        if not loop or out_of_time():
            return sent
