"""The Foxglove server of a replay (``uav-twin replay --serve``): a run's MCAP log streamed through the
foxglove SDK's WebSocket server at a chosen simulated speed (:func:`serve`)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from uav_twin.missions.mcaplog import LogReader
from uav_twin.twin.model.errors import UavTwinError


def serve(
    path: str | Path,
    speed: float = 60.0,
    host: str = "127.0.0.1",
    port: int = 8765,
    loop: bool = False,
    max_wall_s: float | None = None,
    linger: bool = False,
) -> int:
    """Stream the log through the foxglove SDK WebSocket server at ``speed`` simulated seconds per wall
    second; returns the messages sent.  ``loop``: start over at the end; ``linger``: keep the server up
    after the end (until Ctrl-C); ``max_wall_s``: stop after this long whatever happens."""
    import foxglove

    ctx = foxglove.Context()
    try:
        server = foxglove.start_server(name="uav-twin replay", host=host, port=port, context=ctx)
    except Exception as err:
        raise UavTwinError(f"--serve: cannot listen on {host}:{port} ({err})") from None
    chans: dict[tuple[str, str], Any] = {}
    sent = 0
    wall0 = time.monotonic()

    def out_of_time() -> bool:
        return max_wall_s is not None and time.monotonic() - wall0 > max_wall_s

    try:
        while True:
            reader = LogReader(path)  # streamed, not loaded: a day is millions of messages
            start_wall = start_t = None
            for cid, t_ns, data in reader.records():
                topic, sname, senc, sdata, menc = reader.channels[cid]
                ch = chans.get((topic, sname))
                if ch is None:
                    schema = foxglove.Schema(name=sname, encoding=senc, data=sdata) if sname else None
                    ch = foxglove.Channel(topic, schema=schema, message_encoding=menc, context=ctx)
                    chans[(topic, sname)] = ch
                if start_wall is None:
                    start_wall, start_t = time.monotonic(), t_ns
                due = start_wall + (t_ns - start_t) / 1e9 / speed
                while (wait := due - time.monotonic()) > 0:
                    time.sleep(min(wait, 0.25))
                    if out_of_time():
                        return sent
                ch.log(data, log_time=t_ns)
                sent += 1
                if sent & 1023 == 0 and out_of_time():
                    return sent
            if sent == 0:
                raise UavTwinError(f"{path}: no messages to stream")
            if not loop:
                break
        while linger and not out_of_time():
            time.sleep(0.25)
    finally:
        server.stop()
    return sent
