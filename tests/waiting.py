"""Waiting on observable state instead of sleeping a fixed time (tests that watch processes)."""

from __future__ import annotations

import time
from collections.abc import Callable


def wait_until(what: Callable[[], object], timeout: float, why: str,
               every: float = 0.1) -> object:
    """`what()`'s first truthy value, polled every `every` s; AssertionError(why) at `timeout`."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = what()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(why)
