"""Operator stops by signal: SIGINT (Ctrl-C), SIGTERM (``kill``, a service manager), SIGHUP (the terminal closed).

:class:`StopSignals` is installed around a flight by the caller that owns the main thread (``sfdeploy fly``).
All three signals mean "stop the flight now" and none of them may kill the process before the
vehicle has its stop command and the flight log is complete:

- while the flight is being set up (connecting, arming, computing the plan) the first signal raises
  :class:`OperatorStop` at once, and the set-up code stops the vehicle on its way out;
- while the control loop runs (after :meth:`StopSignals.hold`) the signal is only recorded, and the
  loop raises :class:`OperatorStop` itself at the start of the next control period (:meth:`check`),
  so the stop goes out within one period and never from the middle of a send;
- every further signal (a second Ctrl-C) is counted and nothing more: it cannot cut the stop
  command, the closing of the link or the completion of the log's sidecar short.

Exit codes follow the shell's convention, 128 + the signal number: 130 SIGINT, 143 SIGTERM, 129 SIGHUP.
"""

from __future__ import annotations

import signal
import threading
import time

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def signal_name(signum: int) -> str:
    """``SIGTERM`` for 15, and so on."""
    return signal.Signals(signum).name


def stop_reason(signum: int) -> str:
    """The flight log's reason for a flight ended by ``signum``."""
    if signum == signal.SIGINT:
        return "Ctrl-C: stopped by the operator"
    return f"{signal_name(signum)}: stopped by the operator"


class OperatorStop(KeyboardInterrupt):
    """The operator asked the flight to stop with ``signum``; a KeyboardInterrupt, so code that handles
    Ctrl-C handles SIGTERM and SIGHUP the same way."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(stop_reason(signum))
        self.signum = signum

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class StopSignals:
    """SIGINT, SIGTERM and SIGHUP as operator stops for the duration of a ``with`` block (main thread only;
    elsewhere it installs nothing and the loop still catches a plain KeyboardInterrupt).

    ``received``: (signal number, time.monotonic() s) of every signal in order.
    """

    def __init__(self) -> None:
        self.received: list[tuple[int, float]] = []
        self._raise = True
        self._previous: dict[int, object] = {}

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for s in STOP_SIGNALS:
                self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous.clear()

    def _handle(self, signum: int, _frame) -> None:
        self.received.append((signum, time.monotonic()))
        if len(self.received) == 1 and self._raise:
            self._raise = False  # whatever runs next (the stop, the log) is not interrupted again
            raise OperatorStop(signum)

    def hold(self) -> None:
        """From now on signals are recorded only: the control loop polls :meth:`check` every period, and an
        error path that is stopping the vehicle is not interrupted."""
        self._raise = False

    def check(self) -> None:
        """Raise OperatorStop if a signal has arrived."""
        if self.received:
            raise OperatorStop(self.received[0][0])

    @property
    def first_at(self) -> float | None:
        """time.monotonic() of the first signal, or None."""
        return self.received[0][1] if self.received else None
