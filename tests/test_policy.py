import io
import os
import pickle
import zipfile

import pytest
import torch

from sfdeploy.errors import InputError, UnsafeCheckpointError
from sfdeploy.policy import ActionScaling, ObservationSpec, export_bundle, load_policy
from sfdeploy.policy.checkpoint import actor_from_checkpoint, load_checkpoint
from sfdeploy.policy.export import export_difference
from sfdeploy.policy.observation import build_observation
from sfdeploy.policy.safe_load import safe_torch_load
from sfdeploy.policy.simpleflight_import import import_simpleflight
from sfdeploy.types import CTBR, State


class Exploit:
    """A pickle payload that would run a shell command when loaded."""

    def __reduce__(self):
        return (os.system, ("touch /tmp/sfdeploy_pwned",))


def test_malicious_global_is_refused(tmp_path):
    path = tmp_path / "evil.pt"
    torch.save({"actor": torch.zeros(3), "payload": Exploit()}, path)
    with pytest.raises(UnsafeCheckpointError, match="refused"):
        safe_torch_load(path)
    assert not os.path.exists("/tmp/sfdeploy_pwned")


def test_truncated_and_foreign_checkpoints(tmp_path, simpleflight_checkpoint):
    cut = tmp_path / "cut.pt"
    cut.write_bytes(simpleflight_checkpoint.read_bytes()[:200_000])
    with pytest.raises(InputError, match="truncated"):
        safe_torch_load(cut)
    plain = tmp_path / "plain.pt"
    torch.save({"weights": torch.zeros(2)}, plain)
    with pytest.raises(InputError, match="not an sfdeploy checkpoint"):
        load_checkpoint(plain)


def test_import_released_checkpoint(simpleflight_checkpoint, vehicle):
    meta, actor = import_simpleflight(simpleflight_checkpoint, vehicle)
    assert meta.provenance["sha256_matches_release"]
    assert meta.hidden == [256, 256, 256] and meta.observation.dim == 42
    assert torch.allclose(actor.log_std.detach(), torch.tensor([-3.86, -3.98, -4.93, -4.33]), atol=0.01)
    assert meta.action.thrust_full_scale == pytest.approx(4 * 0.12596, rel=1e-4)


def test_torchscript_export_matches_eager(tmp_path, simpleflight_checkpoint, vehicle):
    meta, actor = import_simpleflight(simpleflight_checkpoint, vehicle)
    bundle = export_bundle(tmp_path / "b", meta, actor)
    ts = load_policy(bundle)
    assert isinstance(ts.module, torch.jit.ScriptModule) and ts.metadata.to_dict() == meta.to_dict()
    obs = torch.randn(10_000, 42, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        diff = (ts.module(obs) - actor(obs)).abs().max().item()
    assert diff < 1e-6 and export_difference(bundle, actor) == diff
    again = actor_from_checkpoint(load_checkpoint(bundle / "checkpoint.pt"))
    assert all(torch.equal(a, b) for a, b in zip(again.state_dict().values(), actor.state_dict().values()))


def test_shipped_bundle_is_the_released_policy(released_policy, simpleflight_checkpoint, vehicle):
    _, actor = import_simpleflight(simpleflight_checkpoint, vehicle)
    obs = torch.randn(64, 42, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        assert torch.allclose(released_policy.module(obs), actor(obs), atol=1e-6)


def test_observation_layout():
    spec = ObservationSpec()
    s = State(p=torch.tensor([[0.1, 0.2, 0.9]]), q=torch.tensor([[0.7071068, 0.0, 0.0, 0.7071068]]),  # yaw +90
              v=torch.tensor([[0.5, -0.5, 0.1]]), w=torch.zeros(1, 3))
    ref = torch.arange(30, dtype=torch.float32).reshape(1, 10, 3)
    obs = build_observation(spec, s, ref)
    assert obs.shape == (1, 42)
    assert torch.allclose(obs[0, :3], torch.tensor([0.0, 1.0, 2.0]) - s.p[0])  # first point, x y z
    assert torch.allclose(obs[0, 27:30], torch.tensor([27.0, 28.0, 29.0]) - s.p[0])
    assert torch.allclose(obs[0, 30:33], s.v[0])
    # heading (body x) points to world +y, lateral (body y) to world -x, up stays up
    assert torch.allclose(obs[0, 33:], torch.tensor([0, 1, 0, -1, 0, 0, 0, 0, 1.0]), atol=1e-6)
    assert ObservationSpec(attitude="quat").dim == 37


def test_action_scaling():
    sc = ActionScaling(thrust_full_scale=0.504)
    cmd = sc.to_ctbr(torch.tensor([[0.5, -1.0, 0.0, 1.0], [0.0, 0.0, 0.0, -1.0]]))
    assert torch.allclose(cmd.rates[0], torch.tensor([torch.pi / 2, -torch.pi, 0.0]))
    assert torch.allclose(cmd.thrust, torch.tensor([0.9 * 0.504, 0.0]))  # clamp at 0.9
    a = torch.tensor([[0.1, 0.2, -0.3, 0.25]])
    assert torch.allclose(sc.from_ctbr(sc.to_ctbr(a)), a, atol=1e-6)
