"""Free loopback UDP ports for a fleet: runs side by side on one machine (tests, sweep cells) each
draw their own base port instead of sharing the default 14540."""

from __future__ import annotations

import random
import socket


def port_free(port: int, kind: int = socket.SOCK_DGRAM) -> bool:
    """Whether ``port`` on 127.0.0.1 can be bound right now (``kind``: UDP, or ``socket.SOCK_STREAM``)."""
    s = socket.socket(socket.AF_INET, kind)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def free_base_port(
    n: int, offset: int = 1000, ports: tuple[int, int] = (20000, 39999), tries: int = 400
) -> int:
    """A base port for ``n`` vehicles: base + i (the client side) and base + offset + i (the twin's own
    ports) all free right now (UDP, loopback), drawn at random from ``ports`` so that runs side by
    side on one machine rarely meet."""
    lo, hi = ports
    rng = random.Random()
    top = hi - offset - n
    for _ in range(tries):
        base = rng.randint(lo, top)
        wanted = [base + i for i in range(n)] + [base + offset + i for i in range(n)]
        if all(port_free(p) for p in wanted):
            return base
    raise RuntimeError(f"no free UDP ports for {n} vehicles in {lo}-{hi}")
