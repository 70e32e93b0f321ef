"""A log-line throttle for the loops' threads (ROS layer, no ROS import).

rclpy's own throttle inspects the caller's frame (file-system calls) on every call, far too
slow for a 1 kHz loop; this one is a clock read and a comparison.
"""
from __future__ import annotations

import math
import time
from typing import Callable


class Throttle:
    """At most one line per ``interval`` seconds; the calls refused in between are counted."""

    def __init__(self, interval: float, clock: Callable[[], float] = time.monotonic):
        self.interval, self.clock = interval, clock
        self._last = -math.inf
        self.suppressed = 0  #: calls refused since the last line let through

    def ready(self) -> int | None:
        """None while within ``interval`` of the last line (counted); else how many were suppressed
        since it (the caller says so in its line), and the interval starts again."""
        now = self.clock()
        if now - self._last < self.interval:
            self.suppressed += 1
            return None
        skipped, self.suppressed, self._last = self.suppressed, 0, now
        return skipped

