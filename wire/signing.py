"""MAVLink 2 signing facts shared by the GCS's link adapter and the simulated vehicle (pymavlink
does the signing itself): the timestamp's epoch and unit, and the messages a signed ArduPilot
link still takes unsigned."""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import ardupilotmega as _v2

# GCS_Signing.cpp's accept_list: a radio's own messages, which it cannot sign
ACCEPT_UNSIGNED = frozenset({_v2.MAVLINK_MSG_ID_RADIO_STATUS, _v2.MAVLINK_MSG_ID_RADIO})
EPOCH_2015 = 1420070400  # s: signing timestamps count 10 us units from 2015-01-01 UTC


def signing_timestamp(unix_s: float | None = None) -> int:
    """A MAVLink signing timestamp (10 us units since 2015-01-01 UTC) for a Unix time (now)."""
    t = time.time() if unix_s is None else unix_s
    return int(max(t - EPOCH_2015, 0.0) * 1e5)
