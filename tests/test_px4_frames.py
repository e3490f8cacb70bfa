"""PX4 frame conversions (ENU/FLU <-> NED/FRD) against hand-computed values, and round trips."""

import math

import pytest
import torch

from sfdeploy import frames as F

H = math.sqrt(0.5)


def test_yaw_plus_90_in_enu_is_nose_north_yaw_0_in_ned():
    # ENU yaw +90 deg: body x points north. In NED that is heading 0, so q_NED<-FRD is the identity.
    q_enu = torch.tensor([H, 0.0, 0.0, H])
    assert torch.allclose(F.quat_enu_flu_to_ned_frd(q_enu), torch.tensor([1.0, 0.0, 0.0, 0.0]), atol=1e-7)
    # ENU yaw 0 (nose east) is NED yaw +90 deg: q = (cos 45, 0, 0, sin 45)
    assert torch.allclose(F.quat_enu_flu_to_ned_frd(torch.tensor([1.0, 0.0, 0.0, 0.0])), torch.tensor([H, 0, 0, H]))
    # and the way back
    assert torch.allclose(F.quat_ned_frd_to_enu_flu(torch.tensor([1.0, 0.0, 0.0, 0.0])), q_enu, atol=1e-7)


def test_positive_flu_pitch_rate_is_negative_frd_pitch_rate():
    # FLU pitch rate +0.5 rad/s (about +y = left: nose down) is q = -0.5 rad/s about FRD +y (right)
    assert torch.equal(F.flu_to_frd(torch.tensor([0.2, 0.5, -0.3])), torch.tensor([0.2, -0.5, 0.3]))
    assert torch.equal(F.frd_to_flu(torch.tensor([0.2, -0.5, 0.3])), torch.tensor([0.2, 0.5, -0.3]))


def test_climbing_velocity_and_position():
    # 1.5 m/s up and 2 m/s east in ENU is vz = -1.5 (NED z is down) and vy (east) = 2 in NED
    assert torch.equal(F.enu_to_ned(torch.tensor([2.0, 0.0, 1.5])), torch.tensor([0.0, 2.0, -1.5]))
    # 1 m above the origin, 3 m north: NED (3, 0, -1)
    assert torch.equal(F.enu_to_ned(torch.tensor([0.0, 3.0, 1.0])), torch.tensor([3.0, 0.0, -1.0]))


def test_state_conversion_known_values():
    # flying north at 2 m/s while climbing 1 m/s, nose north (ENU yaw +90), rolling right (right side down,
    # positive about the forward axis in both FLU and FRD) at 0.4 rad/s, pitching nose-down, yawing left
    p, q, v, w = torch.tensor([1.0, 2.0, 3.0]), torch.tensor([H, 0.0, 0.0, H]), torch.tensor([0.0, 2.0, 1.0]), \
        torch.tensor([0.4, 0.1, 0.2])
    pn, qn, vn, wn = F.state_enu_flu_to_ned_frd(p, q, v, w)
    assert torch.allclose(pn, torch.tensor([2.0, 1.0, -3.0]))
    assert torch.allclose(qn, torch.tensor([1.0, 0.0, 0.0, 0.0]), atol=1e-7)
    assert torch.allclose(vn, torch.tensor([2.0, 0.0, -1.0]))
    assert torch.allclose(wn, torch.tensor([0.4, -0.1, -0.2]))
    # in the body frame FRD the nose points north: forward 2 m/s, climbing = -z (down) -1 m/s
    _, _, vb, _ = F.state_enu_flu_to_ned_frd(p, q, v, w, velocity_in_body=True)
    assert torch.allclose(vb, torch.tensor([2.0, 0.0, -1.0]), atol=1e-6)


@pytest.mark.parametrize("body", [False, True])
def test_state_round_trip(body):
    g = torch.Generator().manual_seed(3)
    p, v, w = (torch.randn(200, 3, generator=g) for _ in range(3))
    q = F.quat_normalize(torch.randn(200, 4, generator=g))
    pb, qb, vb, wb = F.state_ned_frd_to_enu_flu(*F.state_enu_flu_to_ned_frd(p, q, v, w, body), velocity_in_body=body)
    for a, b in ((pb, p), (vb, v), (wb, w)):
        assert torch.allclose(a, b, atol=1e-5)
    assert torch.allclose(F.quat_to_rotmat(qb), F.quat_to_rotmat(q), atol=1e-5)
