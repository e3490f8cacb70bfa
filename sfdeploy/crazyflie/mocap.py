"""Motion-capture poses on the PC through the ``motioncapture`` package (optional extra ``mocap``).

``MocapSource`` reads one rigid body from a mocap system (``vicon``,
``optitrack``, ``qualisys``, ``vrpn``, ``motionanalysis``... or ``mock`` for
tests: ``--mocap mock:cf(0,0,0,1,0,0,0)`` puts a static body named cf at the
origin, the numbers being x, y, z, qw, qx, qy, qz) on its own thread and hands
every pose to a callback. The mocap world frame is taken as the world frame
(z up, ENU); quaternions are (w, x, y, z) body -> world.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

from ..errors import InputError, LinkError

PoseCallback = Callable[[tuple[float, float, float], tuple[float, float, float, float], float], None]
"""``on_pose(position m, quaternion (w, x, y, z), time.time() of arrival)``."""


def parse_mocap_spec(spec: str) -> tuple[str, str, str]:
    """``SYSTEM:HOST:BODY`` (or ``mock:BODY(x,y,z,qw,qx,qy,qz)``) -> (system, host or mock bodies, body name)."""
    system, _, rest = spec.partition(":")
    if system == "mock":
        body = rest.split("(")[0]
        if not body or "(" not in rest:
            raise InputError(f"`mocap` {spec!r}: expected mock:NAME(x,y,z,qw,qx,qy,qz)")
        return system, rest, body
    host, _, body = rest.rpartition(":")
    if not system or not host or not body:
        raise InputError(f"`mocap` {spec!r}: expected SYSTEM:HOST:BODY, e.g. vicon:192.168.1.10:cf1")
    return system, host, body


class MocapSource:
    """Streams the pose of rigid body ``body`` to ``on_pose`` until :meth:`stop`."""

    def __init__(self, spec: str, on_pose: PoseCallback):
        self.system, self.host, self.body = parse_mocap_spec(spec)
        self.on_pose = on_pose
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._times: deque[float] = deque(maxlen=400)
        self.frames = 0

    def start(self) -> None:
        try:
            import motioncapture
        except ImportError:
            raise InputError("`state_source` mocap needs the optional extra: pip install 'sfdeploy[mocap]'") from None
        params = {"rigid_bodies": self.host} if self.system == "mock" else {"hostname": self.host}
        try:
            mc = motioncapture.connect(self.system, params)
        except Exception as e:  # the C++ backends raise RuntimeError with the system's message
            raise LinkError(f"motion capture {self.system} at {self.host}: {e}") from None
        self._thread = threading.Thread(target=self._run, args=(mc,), name="sfdeploy-mocap", daemon=True)
        self._thread.start()

    def _run(self, mc) -> None:
        while not self._stop.is_set():
            mc.waitForNextFrame()
            body = mc.rigidBodies.get(self.body)
            if body is None:
                continue
            now = time.time()
            self._times.append(now)
            self.frames += 1
            r = body.rotation
            self.on_pose(tuple(float(x) for x in body.position), (float(r.w), float(r.x), float(r.y), float(r.z)), now)

    def rate(self) -> float:
        """Frames per second of the tracked body over the last second."""
        now = time.time()
        return float(sum(1 for t in self._times if now - t <= 1.0))

    def stop(self, timeout: float = 0.5) -> None:
        """Stop the thread (a mocap backend blocked waiting for a frame is left to exit on its own; daemon)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
