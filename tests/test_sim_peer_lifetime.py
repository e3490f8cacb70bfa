"""Both simulated peers (sim-server's Crazyflie, px4-sim's PX4) have one lifetime: sfdeploy.sim.peer.SimulatedPeer."""

import time

import pytest
from px4_helpers import AIR, free_udp_port

from sfdeploy.crazyflie.sim_peer import SimCrazyflie
from sfdeploy.px4.sim_peer import Px4SimPeer
from sfdeploy.sim.peer import SimulatedPeer
from sfdeploy.vehicle import load_vehicle

pytestmark = pytest.mark.realtime  # wall-clock real time (pyproject's markers)


def _crazyflie(vehicle):
    return SimCrazyflie(vehicle, port=0, dt=0.01)


def _px4(vehicle):
    return Px4SimPeer(load_vehicle(AIR), f"udpout:127.0.0.1:{free_udp_port()}", rate_hz=100.0)


@pytest.mark.parametrize("make", [_crazyflie, _px4], ids=["crazyflie", "px4"])
def test_with_serve_and_stop_are_the_same_on_both_peers(make, vehicle):
    with make(vehicle) as peer:
        assert isinstance(peer, SimulatedPeer) and peer.alive and peer.failure is None
        time.sleep(0.1)
    assert not peer.alive
    peer.stop()  # a second stop does nothing

    peer, seen = make(vehicle), []
    t0 = time.monotonic()
    peer.serve(0.3, on_status=lambda p: seen.append("status"), status_period=0.1,
               on_event=lambda t, text: seen.append(text))
    assert 0.3 <= time.monotonic() - t0 < 2.0 and not peer.alive and peer.failure is None
    assert seen.count("status") >= 1  # every status_period while it served
    assert [text for _, text in peer.events] == [x for x in seen if x != "status"]  # every event, in order
