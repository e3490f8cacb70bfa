"""Open and close a cflib ``Crazyflie`` without ever hanging.

cflib waits forever for an unanswered request and its sync helpers can hang
when the link dies. Here every blocking step has a timeout:

- :meth:`CflibConnection.open` waits for ``fully_connected`` (TOCs from the
  ``rw_cache`` TOC cache when the vehicle is known, then the param values)
  at most ``timeout`` s;
- link errors raised inside cflib's send path (UDP: a peer that died) are
  handed to cflib on a fresh thread, so they never run while the sending
  thread holds cflib's send lock (cflib would join its ping thread, which
  waits for that lock: a deadlock);
- :meth:`CflibConnection.close` runs ``close_link`` on a helper thread and
  gives up after ``timeout`` s.

cflib's packet thread catches an exception in any packet callback (its own
decoders' and ours) and logs it; :attr:`CflibConnection.callback_errors`
counts those while the connection is open (every cflib connection of the
process), so that malformed input is seen, not just survived.

The same code serves ``radio://`` (a real Crazyradio) and ``udp://`` (the simulated peer).
"""

from __future__ import annotations

import logging
import os
import threading
import time
from pathlib import Path

from ..errors import LinkError

logging.getLogger("cflib").addHandler(logging.NullHandler())  # cflib's warnings must not reach the terminal


def default_cache_dir() -> Path:
    """Where cflib's TOC cache lives (one JSON file per TOC CRC): $SFDEPLOY_CACHE/cflib_toc, else ~/.cache/sfdeploy/."""
    return Path(os.environ.get("SFDEPLOY_CACHE", "~/.cache/sfdeploy")).expanduser() / "cflib_toc"


_drivers_lock = threading.Lock()
_CFLIB_CALLBACK_ERROR = "Exception while doing callback"  # what cflib's packet thread logs when a callback raised


class CallbackErrors(logging.Handler):
    """Counts the callback exceptions cflib's packet thread caught and logged; ``last`` is the last one's final line."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.count = 0
        self.last = ""

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        if text.startswith(_CFLIB_CALLBACK_ERROR):
            self.count += 1
            self.last = [ln for ln in text.splitlines() if ln.strip()][-1].strip()


def init_cflib_drivers() -> None:
    """``cflib.crtp.init_drivers()`` once per process."""
    import cflib.crtp

    with _drivers_lock:
        if not cflib.crtp.CLASSES:
            cflib.crtp.init_drivers()


def _first_line(message: str) -> str:
    lines = [ln.strip() for ln in str(message).splitlines() if ln.strip()]
    return lines[0] if lines else "unknown error"


class CflibConnection:
    """One cflib connection to ``uri`` with a TOC cache in ``cache_dir``."""

    def __init__(self, uri: str, cache_dir: Path | str | None = None, timeout: float = 10.0):
        if not (uri.startswith("radio://") or uri.startswith("udp://") or uri.startswith("usb://")):
            raise LinkError(f"{uri!r}: not a Crazyflie URI (radio://0/80/2M/E7E7E7E7E7 or udp://127.0.0.1:19850)")
        self.uri = uri
        self.cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self.timeout = timeout
        self.cf = None
        self.connect_time: float | None = None  # s from open_link to fully connected
        self.lost = threading.Event()
        self.lost_reason = ""
        self._error_reported = False
        self.callback_errors = CallbackErrors()

    def open(self):
        """Connect and wait until fully connected; returns the cflib ``Crazyflie``. Raises LinkError."""
        init_cflib_drivers()
        from cflib.crazyflie import Crazyflie

        self.cache_dir.mkdir(parents=True, exist_ok=True)
        cf = Crazyflie(rw_cache=str(self.cache_dir))
        self.cf = cf
        logging.getLogger("cflib.crazyflie").addHandler(self.callback_errors)
        ready = threading.Event()
        failure: list[str] = []

        def on_failed(_uri: str, msg: str) -> None:
            refused = "Connection refused" in str(msg)
            failure.append("nothing answers there (connection refused: is the vehicle or `sfdeploy sim-server` "
                           "running?)" if refused else _first_line(msg))
            ready.set()

        def on_lost(_uri: str, msg: str) -> None:
            self.lost_reason = _first_line(msg)
            self.lost.set()
            ready.set()

        cf.fully_connected.add_callback(lambda _uri: ready.set())
        cf.connection_failed.add_callback(on_failed)
        cf.connection_lost.add_callback(on_lost)
        t0 = time.perf_counter()
        cf.open_link(self.uri)
        self._defer_send_errors()
        if not ready.wait(self.timeout):
            self.close()
            raise LinkError(f"{self.uri}: no complete answer within {self.timeout:g} s "
                            "(is the Crazyflie on and in range, or `sfdeploy sim-server` running?)")
        if failure or self.lost.is_set():
            self.close()
            raise LinkError(f"{self.uri}: connection failed: {failure[0] if failure else self.lost_reason}")
        self.connect_time = time.perf_counter() - t0
        return cf

    def _defer_send_errors(self) -> None:
        driver = self.cf.link
        if driver is None or not hasattr(driver, "link_error_callback"):
            return
        report = driver.link_error_callback

        def deferred(msg: str) -> None:
            if self._error_reported:
                return
            self._error_reported = True
            threading.Thread(target=report, args=(msg,), name="sfdeploy-cflib-error", daemon=True).start()

        driver.link_error_callback = deferred

    @property
    def alive(self) -> bool:
        return self.cf is not None and self.cf.link is not None and not self.lost.is_set()

    def close(self, timeout: float = 3.0) -> bool:
        """Close the link; True if cflib finished closing within ``timeout`` s. Never raises."""
        cf, self.cf = self.cf, None
        if cf is None:
            return True
        logging.getLogger("cflib.crazyflie").removeHandler(self.callback_errors)

        def close_link() -> None:
            try:
                cf.close_link()
            except Exception:  # closing a broken link may fail inside cflib; nothing left to do
                pass

        t = threading.Thread(target=close_link, name="sfdeploy-cflib-close", daemon=True)
        t.start()
        t.join(timeout)
        return not t.is_alive()
