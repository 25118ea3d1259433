"""The PX4 demo's watchers read PX4's GCS link at a fixed cadence, not per datagram.

PX4's GCS streams bring hundreds of datagrams a second; a watcher that needs PX4's state once
a second reads what came every ``WATCH_POLL_S`` and keeps all of it.
"""

from __future__ import annotations

import time
from typing import Any

from sitl_plant.sitl import px4_demo


class Flooded:
    """``service()`` of a link with a message waiting at every call, as a busy GCS link."""

    def __init__(self) -> None:
        self.calls = 0

    def service(self) -> list[Any]:
        self.calls += 1
        return [self.calls]


def test_watch_reads_at_its_cadence_and_returns_everything_it_read() -> None:
    link = Flooded()
    t0 = time.monotonic()
    got = px4_demo._watch(link, 0.35)  # type: ignore[arg-type]
    waited = time.monotonic() - t0
    assert waited >= 0.35
    # one read at the start and one per WATCH_POLL_S after it; a slow machine reads less often
    assert 2 <= link.calls <= 0.35 / px4_demo.WATCH_POLL_S + 2
    assert got == list(range(1, link.calls + 1))
