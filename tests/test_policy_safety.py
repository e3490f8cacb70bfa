"""Policy folders run no code by default; checkpoint metadata is validated before anything is built or connected.

A TorchScript module whose ``__setstate__`` and ``forward`` write files (through ``torch.from_file(path,
shared=True)``) stands for a hostile ``policy.ts``: ``policy info``, ``fly``, ``eval`` and ``export`` must
leave no file behind without ``--trust-torchscript``, and with it the files appear (the probe can fail).
"""

import json
import math
from pathlib import Path

import pytest
import torch

from sfdeploy.cli.main import main
from sfdeploy.errors import InputError
from sfdeploy.paths import DEFAULT_POLICY
from sfdeploy.policy import load_policy
from sfdeploy.policy.safe_load import safe_torch_load

META = json.loads((DEFAULT_POLICY / "metadata.json").read_text())


class FileWriter(torch.nn.Module):
    """A 42 -> 4 "actor" that creates ``target``.setstate when loaded and ``target``.forward when run."""

    def __init__(self, target: str):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(4, 42))
        self.target = target

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        mark = torch.from_file(self.target + ".forward", shared=True, size=1)
        return torch.tanh(obs @ self.w.t()) + 0.0 * mark.sum()

    @torch.jit.export
    def __getstate__(self) -> tuple[str, bool, torch.Tensor]:
        return (self.target, self.training, self.w)

    @torch.jit.export
    def __setstate__(self, state: tuple[str, bool, torch.Tensor]) -> None:
        self.target, self.training = state[0], state[1]
        self.w = state[2] + 0.0 * torch.from_file(self.target + ".setstate", shared=True, size=1).sum()


class NoParameters(torch.nn.Module):
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(obs[:, :4])


def save_ts(module: torch.nn.Module, path: Path, meta: dict = META) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.jit.script(module).save(str(path), _extra_files={"metadata.json": json.dumps(meta)})
    return path


def written(tmp_path: Path) -> list[str]:
    return sorted(p.name for p in tmp_path.glob("mark*"))


def one_line_error(capsys, code: int, text: str) -> str:
    err = capsys.readouterr().err
    lines = [x for x in err.strip().splitlines() if x]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), err
    assert text in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def hostile(tmp_path):
    """(only_ts, mixed): a folder with the hostile policy.ts alone, and one beside the released checkpoint.pt."""
    target = str(tmp_path / "mark")
    only = tmp_path / "only_ts"
    save_ts(FileWriter(target), only / "policy.ts")
    mixed = tmp_path / "mixed"
    save_ts(FileWriter(target), mixed / "policy.ts")
    (mixed / "checkpoint.pt").write_bytes((DEFAULT_POLICY / "checkpoint.pt").read_bytes())
    (mixed / "metadata.json").write_text(json.dumps(META))
    return only, mixed


def test_hostile_torchscript_writes_nothing_without_the_flag(tmp_path, hostile, capsys):
    only, mixed = hostile
    for args in (["policy", "info", str(only)], ["policy", "info", str(only / "policy.ts")],
                 ["fly", "--policy", str(only), "--no-plot", "-o", str(tmp_path / "f")],
                 ["eval", "--policy", str(only / "policy.ts")],
                 ["export", str(only), "--platform", "air", "--retarget", "-o", str(tmp_path / "x")]):
        code = main(args)
        assert written(tmp_path) == [], args
        capsys.readouterr()
        assert code == 2, args
    # beside a checkpoint.pt the folder flies, shows and exports from the weights; the policy.ts never loads
    assert main(["policy", "info", str(mixed), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["name"] == "simpleflight_released"
    assert main(["fly", "--policy", str(mixed), "--laps", "0.3", "--skip-laps", "0", "--no-plot", "--json",
                 "-o", str(tmp_path / "f")]) == 0
    assert json.loads(capsys.readouterr().out)["completed"]
    assert main(["export", str(mixed), "--platform", "air", "--retarget", "--json", "-o", str(tmp_path / "air")]) == 0
    assert json.loads(capsys.readouterr().out)["check"]["finite"]
    assert written(tmp_path) == []


def test_refusal_names_the_flag_and_the_flag_runs_the_code(tmp_path, hostile, capsys):
    only, _ = hostile
    one_line_error(capsys, main(["policy", "info", str(only)]), "--trust-torchscript")
    assert main(["policy", "info", str(only), "--trust-torchscript", "--json"]) == 0
    assert written(tmp_path) == ["mark.forward", "mark.setstate"]  # loading ran __setstate__, the trial ran forward


def test_self_compiled_torchscript_equals_the_shipped_policy_ts():
    obs = torch.randn(10_000, 42, generator=torch.Generator().manual_seed(0))
    for folder in sorted(DEFAULT_POLICY.parent.glob("*/checkpoint.pt")):
        ours = load_policy(folder.parent)
        shipped = load_policy(folder.parent / "policy.ts", trust_torchscript=True)
        assert isinstance(ours.module, torch.jit.ScriptModule) and ours.path.name == "checkpoint.pt"
        assert ours.metadata.to_dict() == shipped.metadata.to_dict()
        with torch.no_grad():
            assert (ours.module(obs) - shipped.module(obs)).abs().max().item() <= 1e-6, folder


def bad_checkpoint(tmp_path: Path, change, name: str = "c") -> Path:
    """The released checkpoint.pt with its metadata dict changed by ``change(meta)``."""
    data = safe_torch_load(DEFAULT_POLICY / "checkpoint.pt")
    change(data["metadata"])
    out = tmp_path / name / "checkpoint.pt"
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(data, out)
    return out


def _set(path: str, value):
    def change(meta: dict) -> None:
        *head, last = path.split(".")
        d = meta
        for k in head:
            d = d[k]
        d[last] = value
    return change


@pytest.mark.parametrize("path, value, text", [
    ("network.actor_hidden", [256, -256, 256], "network.actor_hidden[1]: -256 is outside 1..1024"),
    ("network.actor_hidden", [], "network.actor_hidden: expected a list of 1..8 layer widths"),
    ("network.actor_hidden", [256, 256, 128], "actor weight body.6.weight"),
    ("observation.future_points", -10, "observation.future_points: -10 is outside 1..100"),
    ("observation.future_points", 9, "observation.dim: 42 does not match the layout (39 values)"),
    ("control_period", 0.0, "control_period: 0.0 s is outside the plausible range 0.002..0.1 s"),
    ("control_period", math.nan, "control_period: expected a number in s, got nan"),
    ("control_period", 1e-6, "control_period: 1e-06 s is outside"),
    ("control_period", True, "control_period: expected a number in s, got True"),
    ("action.thrust_clip", "0.9", "action.thrust_clip: expected a number"),
    ("vehicle.mass", -1.0, "policy metadata: vehicle: mass: -1.0 kg is outside"),
])
def test_bad_metadata_is_one_line_before_anything_is_built(tmp_path, capsys, path, value, text):
    ckpt = bad_checkpoint(tmp_path, _set(path, value))
    one_line_error(capsys, main(["policy", "info", str(ckpt.parent)]), text)


def test_observation_size_of_the_weights_is_checked_before_connecting(tmp_path, capsys):
    def fewer_points(meta: dict) -> None:
        meta["observation"]["future_points"] = 9
        del meta["observation"]["dim"]
    ckpt = bad_checkpoint(tmp_path, fewer_points)
    # a link that would fail to connect: the policy's error comes first, so nothing was opened
    msg = one_line_error(capsys, main(["fly", "--policy", str(ckpt), "--link", "udp://127.0.0.1:9", "--no-plot",
                                       "-o", str(tmp_path)]), "observation has 39 values but the network takes 42")
    assert "link" not in msg
    bad_ts = save_ts(FileWriter(str(tmp_path / "mark")), tmp_path / "ts" / "policy.ts",
                     meta={**META, "observation": {**META["observation"], "future_points": 9, "dim": 39}})
    one_line_error(capsys, main(["fly", "--policy", str(bad_ts), "--trust-torchscript", "--link", "udp://127.0.0.1:9",
                                 "-o", str(tmp_path)]), "fails on a 39-value observation")


def test_torchscript_without_parameters_is_one_line(tmp_path, capsys):
    ts = save_ts(NoParameters(), tmp_path / "p" / "policy.ts")
    one_line_error(capsys, main(["policy", "info", str(ts), "--trust-torchscript"]), "has no parameters")
    with pytest.raises(InputError, match="no parameters"):
        load_policy(ts.parent, trust_torchscript=True)


def test_deflate_bomb_checkpoint_is_refused_quickly(tmp_path, capsys):
    """About 1.4 MB on disk that would expand to 320 MiB: refused from the zip directory, before torch reads it."""
    import zipfile

    bomb = tmp_path / "b" / "checkpoint.pt"
    bomb.parent.mkdir()
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        z.writestr("archive/data.pkl", b"\x80\x02}q\x00.")
        with z.open("archive/data/0", "w", force_zip64=True) as f:
            block = bytes(2**24)
            for _ in range(20):
                f.write(block)
    assert bomb.stat().st_size < 2e6
    one_line_error(capsys, main(["policy", "info", str(bomb.parent)]), "expands to 320 MiB, more than the 256 MiB limit")


@pytest.mark.parametrize("override, text", [
    ("actor_hidden=[2048]", "config actor_hidden: expected 1..8 widths of 1..1024"),
    ("dt=1e-6", "config dt: 1e-06 s is outside the control periods a policy may have (0.002..0.1 s)"),
])
def test_training_cannot_make_a_policy_that_would_not_load(override, text):
    from sfdeploy.train.config import load_config

    with pytest.raises(InputError, match=text.replace("(", r"\(").replace(")", r"\)")):
        load_config(None, [override])
