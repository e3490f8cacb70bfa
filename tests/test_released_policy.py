"""Acceptance: the released SimpleFlight policy in our simulator with the SimpleFlight parameters.

10 laps of the figure-eight, MED over laps 2-10: slow <= 0.020 m, normal <= 0.035 m,
fast <= 0.050 m (a careful re-implementation measured 0.013 / 0.025 / 0.030 m).
"""

import pytest

from sfdeploy.control import PolicyController
from sfdeploy.evaluate import Case, rollout, score_case
from sfdeploy.trajectories import make_trajectory


@pytest.mark.parametrize("speed, limit, near", [("slow", 0.020, 0.013), ("normal", 0.035, 0.025), ("fast", 0.050, 0.030)])
def test_figure_eight_ten_laps(vehicle, released_policy, speed, limit, near):
    case = Case(f"figure8 {speed}", "figure8", speed, laps=10)
    traj = make_trajectory("figure8", speed, laps=10)
    result = score_case(case, traj, rollout(PolicyController(released_policy), vehicle, traj))
    assert result.summary.failures == 0
    assert result.summary.mean <= limit
    assert result.summary.mean == pytest.approx(near, abs=0.003)
