"""Ctrl-C, SIGTERM and SIGHUP end a campaign or a search the same way.

While :func:`interrupts_as_keyboard` is active, SIGTERM (a job scheduler, ``kill``) and SIGHUP
(a closed terminal) raise :class:`KeyboardInterrupt` in the main thread, as Ctrl-C does: the
runner stops and reaps its workers, every finished run is already stored, and the command
writes a summary marked incomplete and says how to resume. The exit code is 128 + the signal's
number (130 for Ctrl-C, 143 for SIGTERM, 129 for SIGHUP), as shells report it.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

CAUGHT = (signal.SIGTERM, signal.SIGHUP)


class Interruption:
    """Which signal interrupted the work (SIGINT unless another was caught)."""

    def __init__(self) -> None:
        self.signal = signal.SIGINT

    @property
    def exit_code(self) -> int:
        return 128 + int(self.signal)

    @property
    def name(self) -> str:
        return signal.Signals(self.signal).name


@contextmanager
def interrupts_as_keyboard() -> Iterator[Interruption]:
    interruption = Interruption()

    def handler(number: int, frame: FrameType | None) -> None:
        interruption.signal = signal.Signals(number)
        raise KeyboardInterrupt

    previous = {number: signal.signal(number, handler) for number in CAUGHT}
    try:
        yield interruption
    finally:
        for number, old in previous.items():
            signal.signal(number, old)
