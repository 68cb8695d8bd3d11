"""Link impairment model: seeded loss, delay, duplication and reordering with exact counts."""

from __future__ import annotations

import pytest

from uav_twin.twin.emulator.netem import ImpairedLink, LinkFaults
from uav_twin.twin.model.errors import UavTwinError


def test_parse_and_errors():
    f = LinkFaults.parse("loss=0.2, delay=50,jitter=5,duplicate=0.1,reorder=0.05")
    assert (f.loss, f.delay, f.jitter, f.duplicate, f.reorder) == (0.2, 50.0, 5.0, 0.1, 0.05)
    assert f.active and not LinkFaults().active
    for bad, needle in (
        ("loss=2", "probability"),
        ("speed=3", "expected NAME=VALUE"),
        ("delay=x", "not a number"),
    ):
        with pytest.raises(UavTwinError, match=needle):
            LinkFaults.parse(bad)


def test_loss_rate_is_close_to_requested_and_seeded():
    link = ImpairedLink(LinkFaults(loss=0.2), seed=7)
    out = sum(len(link.submit(b"x", 0.0)) for _ in range(20_000))
    assert link.stats.dropped + out == 20_000
    assert 0.18 < link.stats.dropped / 20_000 < 0.22
    again = ImpairedLink(LinkFaults(loss=0.2), seed=7)
    assert sum(len(again.submit(b"x", 0.0)) for _ in range(20_000)) == out


def test_delay_holds_datagrams_until_due_in_order():
    link = ImpairedLink(LinkFaults(delay=50), seed=1)
    assert link.submit(b"a", 0.0) == [] and link.submit(b"b", 0.001) == []
    assert link.due(0.049) == []
    assert link.next_due() == pytest.approx(0.050)
    assert link.due(0.0511) == [b"a", b"b"]
    assert link.stats.delayed == 2 and link.stats.passed == 2


def test_duplicate_and_reorder():
    dup = ImpairedLink(LinkFaults(duplicate=1.0))
    assert dup.submit(b"a", 0.0) == [b"a", b"a"] and dup.stats.duplicated == 1
    ro = ImpairedLink(LinkFaults(reorder=0.5), seed=3)
    sent = []
    for k in range(200):
        sent += ro.submit(bytes([k]), k * 0.001)
        sent += ro.due(k * 0.001)
    sent += ro.due(10.0)
    assert sorted(sent) == [bytes([k]) for k in range(200)]
    assert sent != sorted(sent) and ro.stats.reordered > 50
