"""Library imports and calls leave process-wide settings alone: no environment variables, no torch thread count."""

import os
import subprocess
import sys

import torch

from sfdeploy.control import GeometricController
from sfdeploy.evaluate import Case, evaluate
from sfdeploy.threads import torch_threads


def test_mavlink_speaks_version_2_without_setting_the_environment():
    code = ("import os; before = dict(os.environ); "
            "from sfdeploy.px4.mavlink_io import open_connection; import sfdeploy.px4.link, sfdeploy.px4.sim_peer; "
            "c = open_connection('udpin:127.0.0.1:0', 1, 191); "
            "import sys; print(c.WIRE_PROTOCOL_VERSION, sys.modules[type(c.mav).__module__].WIRE_PROTOCOL_VERSION, 'MAVLINK20' in os.environ, "
            "{k for k in os.environ if k not in before} - {'MAVLINK_DIALECT'}); c.close()")
    env = {k: v for k, v in os.environ.items() if not k.startswith("MAVLINK")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["2.0", "2.0", "False", "set()"]  # (pymavlink itself defaults MAVLINK_DIALECT)


def test_evaluate_leaves_the_torch_thread_count_to_its_caller(vehicle, monkeypatch):
    calls = []
    monkeypatch.setattr(torch, "set_num_threads", calls.append)
    res = evaluate(GeometricController(vehicle), vehicle, (Case("zigzag", "zigzag", duration=1.0, seeds=1),))
    assert calls == [] and res[0].summary.failures == 0


def test_torch_threads_sets_the_count_for_its_body_only():
    before = torch.get_num_threads()
    with torch_threads(2):
        assert torch.get_num_threads() == 2
    assert torch.get_num_threads() == before
