"""MAVLink 2 message signing for the twin's links and the executor (pymavlink's signing).

A key file holds the 32-byte secret: 64 hex characters, or any other text, taken as a passphrase
and hashed with SHA-256 (the convention of MAVProxy's ``signing setup PASSPHRASE``).

With signing on, a receiver accepts a message only when its signature is good; unsigned or
wrongly signed messages are rejected and counted, except the message ids in ``accept_unsigned``
(by default HEARTBEAT and RADIO_STATUS, as ArduPilot does), so unsigned clients can still see and
be seen but cannot command.  Outgoing messages are signed, and stay readable by clients without
the key (a MAVLink 2 parser without a key ignores the signature).  MAVSDK 4.1 cannot sign: its
links must stay unsigned (see docs/security.md).
"""

from __future__ import annotations

import hashlib
import re
import time
from collections.abc import Iterable
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

from uav_twin.twin.model.errors import UavTwinError

DEFAULT_ACCEPT_UNSIGNED = frozenset({mavlink2.MAVLINK_MSG_ID_HEARTBEAT, mavlink2.MAVLINK_MSG_ID_RADIO_STATUS})
_EPOCH_2015 = 1420070400


def load_key(path: str | Path) -> bytes:
    """Read a signing key file (64 hex chars, or a passphrase hashed with SHA-256)."""
    p = Path(path)
    if not p.is_file():
        raise UavTwinError(f"{p}: signing key file not found (write 64 hex characters or a passphrase)")
    text = p.read_text(encoding="utf-8", errors="replace").strip()
    if not text:
        raise UavTwinError(f"{p}: signing key file is empty (write 64 hex characters or a passphrase)")
    if re.fullmatch(r"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()


def enable_signing(
    mav: mavlink2.MAVLink,
    key: bytes,
    link_id: int = 0,
    *,
    sign_outgoing: bool = True,
    accept_unsigned: Iterable[int] = DEFAULT_ACCEPT_UNSIGNED,
) -> None:
    """Turn on signing on a pymavlink ``MAVLink`` protocol object (one link)."""
    if len(key) != 32:
        raise UavTwinError(f"signing key must be 32 bytes, got {len(key)}")
    allowed = frozenset(accept_unsigned)
    s = mav.signing
    s.secret_key = key
    s.sign_outgoing = sign_outgoing
    s.link_id = link_id & 0xFF
    s.allow_unsigned_callback = lambda _mav, msg_id: msg_id in allowed
    # 10 us units since 2015-01-01, as the MAVLink signing spec gives.
    s.timestamp = max(s.timestamp, int((time.time() - _EPOCH_2015) * 100_000))


def signing_stats(mav: mavlink2.MAVLink) -> dict[str, int]:
    """Counters of a link: good / bad signatures, accepted unsigned, rejected."""
    s = mav.signing
    return {
        "good": s.goodsig_count,
        "bad": s.badsig_count,
        "unsigned_accepted": s.unsigned_count,
        "rejected": s.reject_count,
    }
