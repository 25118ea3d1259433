"""Opening the companion's two links from its settings (I/O edge), with one-line errors.

:func:`open_autopilot` opens the MAVLink side (signing from ``mavlink.signing_key``);
:func:`open_drives` the CAN side, retrying an unreachable bus (a ``remote:`` server not up
yet) for ``run.connect_timeout_s`` with a progress line every 5 s. Failures raise ``OSError``
whose message says which side, what it tried and what to check.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import can

from can_paddles.bus import BusConfig, close_bus, open_bus
from can_paddles.driver import PaddleDriver, PaddleDriverConfig
from can_paddles.protocol import InputMode
from companion.process.settings import Settings
from mavlink_bridge.autopilot import AutopilotLink, AutopilotLinkConfig
from mavlink_bridge.signing import SigningConfig

PROGRESS_PERIOD_S = 5.0


def link_config(s: Settings) -> AutopilotLinkConfig:
    """The MAVLink side's configuration (pure)."""
    m = s.mavlink
    signing = (
        SigningConfig(key_path=m.signing_key, link_id=m.link_id, require_signed=m.require_signed)
        if m.signing_key
        else None
    )
    return AutopilotLinkConfig(
        link=m.link,
        own_sysid=m.own_sysid,
        autopilot_sysid=m.autopilot_sysid,
        autopilot_compid=m.autopilot_compid,
        profile=s.profile,
        control_rate_hz=s.control.rate_hz,
        local_position_rate_hz=m.position_rate_hz,
        state_confirm_timeout_s=s.run.stop_confirm_timeout_s,
        on_autopilot_time=s.control.clock == "autopilot",
        dead_peer_timeout_s=s.run.dead_peer_timeout_s,
        signing=signing,
    )


def driver_config(s: Settings) -> PaddleDriverConfig:
    """The CAN side's configuration (pure): node ids, gear, inversion, limits and timing."""
    c = s.can
    return PaddleDriverConfig(
        left_node_id=c.left_node,
        right_node_id=c.right_node,
        gear_ratio=c.gear_ratio,
        invert_left=c.invert_left,
        invert_right=c.invert_right,
        max_wheel_speed_rad_s=s.model.wheel_speed_max_rad_s,
        lost_timeout_s=c.lost_timeout_s,
        resend_period_s=c.resend_period_s,
        input_mode={"passthrough": InputMode.PASSTHROUGH, "vel_ramp": InputMode.VEL_RAMP}[c.input_mode],
    )


def open_autopilot(s: Settings, clock: Callable[[], float] = time.monotonic) -> AutopilotLink:
    try:
        return AutopilotLink(link_config(s), clock=clock)
    except (OSError, ValueError) as e:
        raise OSError(f"MAVLink link {s.mavlink.link}: cannot open it ({e})") from e


def open_drives(
    s: Settings,
    clock: Callable[[], float] = time.monotonic,
    log: logging.Logger | None = None,
    sleep: Callable[[float], None] = time.sleep,
    driver_clock: Callable[[], float] | None = None,
) -> tuple[PaddleDriver, Callable[[], None]]:
    """The paddle driver on its bus (on ``driver_clock``, default ``clock``), and the bus's closer.

    ``clock`` times the wait for the bus (wall clock)."""
    config = BusConfig.parse(s.can.bus)
    t0 = clock()
    next_progress = t0 + PROGRESS_PERIOD_S
    while True:
        try:
            bus = open_bus(config)
            break
        except (OSError, can.CanError) as e:
            waited = clock() - t0
            if waited >= s.run.connect_timeout_s or not isinstance(e, ConnectionError):
                hint = " (is cdr-plant running with --can-server?)" if config.interface == "remote" else ""
                raise OSError(f"CAN bus {s.can.bus}: cannot open it ({e}) after {waited:.0f} s{hint}") from e
            if log is not None and clock() >= next_progress:
                log.info(
                    "waiting for the CAN bus %s: %.0f s of %.0f s (%s)",
                    s.can.bus,
                    waited,
                    s.run.connect_timeout_s,
                    e,
                )
                next_progress += PROGRESS_PERIOD_S
            sleep(0.2)
    driver = PaddleDriver(bus, driver_config(s), clock=driver_clock or clock)

    def close() -> None:
        try:
            driver.set_wheel_speeds(0.0, 0.0)
            driver.stop()
        finally:
            close_bus(bus)

    return driver, close
