"""What the two simulated peers share around their :class:`~sfdeploy.sim.realtime.RealtimeVehicle`.

The simulated Crazyflie (CRTP over UDP, ``sfdeploy sim-server``) and the simulated PX4 (MAVLink over
UDP, ``sfdeploy px4-sim``) differ in their protocol only. Both have:

- the same lifetime (:class:`SimulatedPeer`): ``start()`` / ``stop()``, ``with peer:``, ``serve()``
  (until a duration, the peer's death, a dead worker thread or Ctrl-C), ``kill()``, :attr:`~SimulatedPeer.failure`;
- the same injected link faults (:class:`FaultConfig`, run by :class:`LinkFaults`): random loss of stream
  packets, burst outages (everything, both ways), an added one-way delay, a peer that dies, an overridden
  battery reading. Times count from take-off (the protocol's first setpoint with thrust). Request and reply
  traffic (TOCs, parameters, commands and their acknowledgements) is not randomly dropped: a real radio
  link resends it, and the UDP drivers do not.
"""

from __future__ import annotations

import abc
import heapq
import itertools
import random
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from ..errors import InputError
from ..units import milliseconds_to_seconds


@dataclass
class FaultConfig:
    """Injected faults. Times in s after take-off; ``loss`` is a probability per stream packet."""

    loss: float = 0.0
    outage_at: float | None = None
    outage_for: float = 0.0
    delay_ms: float = 0.0
    die_at: float | None = None
    vbat: float | None = None  # report this battery voltage (V) instead of the simulated one...
    vbat_at: float | None = None  # ...from this time on (None: from boot)

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss < 1.0:
            raise InputError(f"`loss` {self.loss}: expected a probability in [0, 1)")
        if self.outage_for < 0 or self.delay_ms < 0:
            raise InputError("`outage_for` and `delay_ms` must not be negative")
        if (self.outage_at is None) != (self.outage_for == 0.0):
            raise InputError("`outage_at` and `outage_for` go together")

    def describe(self) -> str:
        parts = []
        if self.loss:
            parts.append(f"loss {self.loss:.0%}")
        if self.outage_at is not None:
            parts.append(f"outage {self.outage_for:g} s at {self.outage_at:g} s")
        if self.delay_ms:
            parts.append(f"delay {self.delay_ms:g} ms")
        if self.die_at is not None:
            parts.append(f"dies at {self.die_at:g} s")
        if self.vbat is not None:
            at = "" if self.vbat_at is None else f" from {self.vbat_at:g} s"
            parts.append(f"battery reads {self.vbat:g} V{at}")
        return ", ".join(parts) or "none"


class DelayLine:
    """Runs callbacks after a fixed delay (s), in order, on its own thread."""

    def __init__(self, delay: float):
        self.delay = delay
        self._heap: list = []
        self._seq = itertools.count()
        self._cv = threading.Condition()
        self._stopped = False
        self._thread = threading.Thread(target=self._run, name="sfdeploy-peer-delay", daemon=True)
        self._thread.start()

    def put(self, fn: Callable[[], None]) -> None:
        with self._cv:
            heapq.heappush(self._heap, (time.monotonic() + self.delay, next(self._seq), fn))
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._stopped and (not self._heap or self._heap[0][0] > time.monotonic()):
                    self._cv.wait(None if not self._heap else max(0.0, self._heap[0][0] - time.monotonic()))
                if self._stopped:
                    return
                _, _, fn = heapq.heappop(self._heap)
            fn()

    def stop(self) -> None:
        with self._cv:
            self._stopped = True
            self._cv.notify()
        self._thread.join(1.0)


class LinkFaults:
    """The faults of :class:`FaultConfig` while a peer runs.

    ``stats`` (the peer's counters) gets ``dropped_in`` / ``dropped_out``; ``on_event(name)`` hears
    ``takeoff``, ``outage_start`` and ``outage_end``; ``kill()`` is called ``die_at`` s after take-off.
    The loss process is seeded (``seed``): the same traffic loses the same packets.
    """

    def __init__(self, config: FaultConfig, seed: int, stats: Counter, on_event: Callable[[str], None],
                 kill: Callable[[], None]):
        self.config = config
        self.stats = stats
        self._on_event = on_event
        self._kill = kill
        self._rng = random.Random(seed)
        self.flight_t0: float | None = None  # time.monotonic() of take-off
        self._outage_seen = False
        self._delay: DelayLine | None = None
        self._die_timer: threading.Timer | None = None

    def start(self) -> None:
        if self.config.delay_ms > 0:
            self._delay = DelayLine(milliseconds_to_seconds(self.config.delay_ms))

    def stop(self) -> None:
        if self._die_timer is not None:
            self._die_timer.cancel()
        if self._delay is not None:
            self._delay.stop()

    def took_off(self) -> None:
        """The first call starts the fault clock (and the timer of ``die_at``)."""
        if self.flight_t0 is not None:
            return
        self.flight_t0 = time.monotonic()
        self._on_event("takeoff")
        if self.config.die_at is not None:
            self._die_timer = threading.Timer(self.config.die_at, self._kill)
            self._die_timer.daemon = True
            self._die_timer.start()

    def in_outage(self) -> bool:
        f = self.config
        if f.outage_at is None or self.flight_t0 is None:
            return False
        dt = time.monotonic() - self.flight_t0
        inside = f.outage_at <= dt < f.outage_at + f.outage_for
        if inside != self._outage_seen:
            self._outage_seen = inside
            self._on_event("outage_start" if inside else "outage_end")
        return inside

    def dropped(self, stream: bool, inbound: bool) -> bool:
        """Whether a packet is lost (and counted): everything in an outage, a stream packet with ``loss``."""
        lost = self.in_outage() or (stream and self.config.loss > 0 and self._rng.random() < self.config.loss)
        if lost:
            self.stats["dropped_in" if inbound else "dropped_out"] += 1
        return lost

    def later(self, fn: Callable[[], None], via: Callable[[Callable[[], None]], None] | None = None) -> None:
        """Run ``fn`` after the one-way delay, or now without one. A delayed ``fn`` runs on the delay thread,
        or is handed to ``via(fn)`` from there (to run on the thread that owns the connection)."""
        if self._delay is None:
            fn()
        else:
            self._delay.put(fn if via is None else lambda: via(fn))

    def battery_fault(self) -> bool:
        """Whether the battery reading is overridden now."""
        f = self.config
        if f.vbat is None:
            return False
        return f.vbat_at is None or (self.flight_t0 is not None and time.monotonic() - self.flight_t0 >= f.vbat_at)

    def reported_vbat(self, vbat: float) -> float:
        """The battery voltage (V) the peer reports for the simulated ``vbat``."""
        return self.config.vbat if self.battery_fault() else vbat


class SimulatedPeer(abc.ABC):
    """The lifetime of a simulated vehicle behind a protocol.

    Subclasses set :attr:`events` (a list of (time, text) the peer appends to), start and stop their threads
    in :meth:`_start_threads` / :meth:`_stop_threads`, say in :meth:`_worker_failure` why a worker thread
    ended by itself, and record events with :meth:`_event`.
    """

    events: list[tuple[float, str]]

    def __init__(self) -> None:
        self.alive = False
        self._stopping = threading.Event()
        self._stopped = False
        self._stop_lock = threading.RLock()  # a second stop() waits until the first has stopped everything
        self._failure: str | None = None

    @abc.abstractmethod
    def _start_threads(self) -> None: ...

    @abc.abstractmethod
    def _stop_threads(self) -> None:
        """Stop every thread and release the socket (called once)."""

    @abc.abstractmethod
    def _worker_failure(self) -> str | None:
        """Why one of the peer's worker threads ended by itself, or None while they all run."""

    @abc.abstractmethod
    def _event(self, text: str) -> None: ...

    def start(self) -> SimulatedPeer:
        """Start serving (returns the peer)."""
        self.alive = True
        self._start_threads()
        return self

    def stop(self) -> None:
        """Stop all threads and close the socket (safe to call twice, and on a peer never started)."""
        self.alive = False
        self._stopping.set()
        with self._stop_lock:
            if not self._stopped:
                self._stopped = True
                self._stop_threads()

    def kill(self) -> None:
        """Die now, like a vehicle whose battery connector came off: no more packets, motors off."""
        self._event("died")
        self.stop()

    def __enter__(self) -> SimulatedPeer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def failure(self) -> str | None:
        """Why a worker thread died while the peer ran (kept once seen), or None."""
        if self._failure is None and self.alive and not self._stopping.is_set():
            self._failure = self._worker_failure()
        return self._failure

    def _poll(self) -> None:
        """Called by :meth:`serve` every poll period on its thread (a subclass's bookkeeping)."""

    def serve(self, duration: float | None = None, on_status: Callable[[SimulatedPeer], None] | None = None,
              status_period: float = 2.0, on_event: Callable[[float, str], None] | None = None,
              poll: float = 0.05) -> None:
        """Start (unless started) and serve until ``duration`` s have passed, the peer died (:meth:`kill`),
        a worker thread died (:attr:`failure`), or Ctrl-C (the KeyboardInterrupt goes on after the stop).

        On this thread: ``on_event(t, text)`` for every event as it comes (the last ones after the stop) and
        ``on_status(peer)`` every ``status_period`` s.
        """
        if not self.alive:
            self.start()
        t_end = None if duration is None else time.monotonic() + duration
        next_status = time.monotonic() + status_period
        shown = 0
        try:
            while self.alive and (t_end is None or time.monotonic() < t_end):
                self._stopping.wait(min(poll, status_period))
                self._poll()
                shown = self._deliver(on_event, shown)
                if self.failure is not None:
                    break
                if on_status is not None and self.alive and time.monotonic() >= next_status:
                    next_status += status_period
                    on_status(self)
        finally:
            self.stop()
            self._deliver(on_event, shown)

    def _deliver(self, on_event: Callable[[float, str], None] | None, shown: int) -> int:
        if on_event is None:
            return len(self.events)
        new = self.events[shown:]
        for t, text in new:
            on_event(t, text)
        return shown + len(new)
