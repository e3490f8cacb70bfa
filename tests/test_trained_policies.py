"""The policies trained here and shipped in policies/: they load as bundles and fly as their READMEs say.

The selective-DR experiment in short: on a vehicle whose k_f is 30 % above the model, the policy
trained with k_f DR tracks the figure-eight normal; the one trained without DR leaves the reference.
"""

import pytest

from sfdeploy.control import PolicyController
from sfdeploy.evaluate import Case, rollout, score_case
from sfdeploy.paths import CALIBRATION_DIR, REPO_ROOT
from sfdeploy.policy import load_policy
from sfdeploy.trajectories import make_trajectory
from sfdeploy.vehicle import load_vehicle

FIG8_NORMAL = Case("figure8 normal", "figure8", "normal", laps=3)


def fly_fig8(policy_name: str, vehicle, calibration=None):
    traj = make_trajectory("figure8", "normal", laps=3)
    ctrl = PolicyController(load_policy(REPO_ROOT / "policies" / policy_name))
    return score_case(FIG8_NORMAL, traj, rollout(ctrl, vehicle, traj, calibration=calibration)).summary


@pytest.mark.parametrize("name, limit", [("crazyflie21_trained", 0.05), ("crazyflie21_trained_no_dr", 0.035)])
def test_shipped_trained_policy_tracks_the_figure_eight(vehicle, name, limit):
    summary = fly_fig8(name, vehicle)
    assert summary.failures == 0 and summary.mean <= limit


def test_dr_policy_survives_k_f_plus_30_percent_where_the_nominal_one_fails(vehicle):
    kf130 = load_vehicle(CALIBRATION_DIR / "crazyflie21_simpleflight_kf130.yaml")
    with_dr = fly_fig8("crazyflie21_trained", kf130, calibration=vehicle)
    without = fly_fig8("crazyflie21_trained_no_dr", kf130, calibration=vehicle)
    assert with_dr.failures == 0 and with_dr.mean <= 0.06
    assert without.failures == without.trials
