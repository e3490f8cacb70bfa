"""sfdeploy.evaluate: the cases fly side by side in one batch and score as if flown one by one."""

import pytest

from sfdeploy.control import GeometricController
from sfdeploy.evaluate import Case, evaluate, rollout, score_case
from sfdeploy.trajectories import make_trajectory


def test_batched_cases_score_like_separate_rollouts(vehicle):
    cases = (Case("figure8 fast", "figure8", "fast", laps=2), Case("pentagram fast", "pentagram", "fast", laps=2),
             Case("zigzag", "zigzag", duration=3.0, seeds=2))
    done = []
    results = evaluate(GeometricController(vehicle), vehicle, cases, seed=3, progress=done.append)
    assert done == ["zigzag", "figure8 fast", "pentagram fast"]  # in the order their time is up (3, 7, 14.3 s)
    for case, res in zip(cases, results):
        traj = make_trajectory(case.trajectory, case.speed, laps=case.laps, duration=case.duration,
                               batch_size=case.seeds if case.trajectory == "zigzag" else 1, seed=3)
        alone = score_case(case, traj, rollout(GeometricController(vehicle), vehicle, traj, seed=3))
        assert res.case == case and len(res.trials) == len(alone.trials)
        assert res.summary.mean == pytest.approx(alone.summary.mean, abs=1e-5)
        assert res.summary.failures == alone.summary.failures == 0
