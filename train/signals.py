"""Stopping a training run where its weights are those of a finished update: SIGINT and SIGTERM are recorded
while the loop runs and acted on at its next env step or iteration end."""

from __future__ import annotations

import signal
import threading


class Stopped(KeyboardInterrupt):
    """SIGINT or SIGTERM (preemption, ``timeout``, ``docker stop``) during training, raised at the next env step or
    iteration end after the checkpoint of the last finished iteration; ``exit_code`` is the shell's 128 + signal."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.exit_code = 128 + signum


class StopSignals:
    """SIGINT and SIGTERM, while installed, recorded in ``signum`` instead of acting at once, so the training
    loop stops where the weights are those of a finished update; a second signal acts as it would without."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict = {}

    def install(self) -> None:
        if threading.current_thread() is threading.main_thread():  # signal handlers are the main thread's
            self._previous = {s: signal.signal(s, self._record) for s in (signal.SIGINT, signal.SIGTERM)}

    def _record(self, signum: int, frame) -> None:
        self.signum = signum
        signal.signal(signum, self._previous[signum])

    def restore(self) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous = {}

