"""The GPU path (``--device cuda``). Without CUDA every command refuses the device with a one-line error;
with CUDA (tests marked ``gpu``) training, evaluation, a simulated flight, the gymnasium env, a sweep
trial and two nccl ranks run on the GPU, and training and evaluation agree with the CPU statistically."""

from __future__ import annotations

import math

import pytest
import torch
import yaml

from sfdeploy.cli.main import main
from sfdeploy.train.config import load_config
from sfdeploy.train.runner import Trainer
from test_distributed import CURVE, REWARD_TOLERANCE


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the refusal on a machine without CUDA")
@pytest.mark.parametrize("command", ["train", "eval", "fly", "sweep"])
def test_cuda_is_refused_in_one_line_without_a_gpu(tmp_path, capsys, command):
    sweep = tmp_path / "s.yaml"
    sweep.write_text("grid: {attitude: [quat]}\n")
    argv = {"train": ["train", "-o", str(tmp_path / "t")], "eval": ["eval"], "fly": ["fly", "-o", str(tmp_path)],
            "sweep": ["sweep", str(sweep), "-o", str(tmp_path / "s"), "--in-process"]}[command]
    assert main(argv + ["--device", "cuda"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --device cuda: CUDA is not available") and err.count("\n") == 1
    assert not (tmp_path / "t").exists() and not (tmp_path / "s").exists()


@pytest.mark.gpu
def test_training_on_the_gpu_learns_like_on_the_cpu(vehicle, tmp_path):
    cfg = CURVE + ["total_frames=2048"]
    cpu = Trainer(vehicle, load_config(None, cfg), tmp_path / "cpu")
    cpu.train()
    gpu = Trainer(vehicle, load_config(None, cfg), tmp_path / "gpu", device="cuda")
    assert next(gpu.actor.parameters()).is_cuda and gpu.env.sim.state.p.is_cuda
    gpu.train()
    for a, b in zip(cpu.state.rows, gpu.state.rows):  # other random streams on the GPU: the same statistics
        assert b["mean_reward"] == pytest.approx(a["mean_reward"], rel=REWARD_TOLERANCE), (a, b)
    gpu.resume()  # a GPU run's checkpoint (CPU tensors) continues on the GPU
    assert gpu.state.iteration == 4
    assert main(["fly", "--policy", str(tmp_path / "gpu"), "--laps", "0.3", "--skip-laps", "0", "--no-plot",
                 "-o", str(tmp_path / "f"), "--device", "cuda", "--json"]) in (0, 3)


@pytest.mark.gpu
def test_evaluation_on_the_gpu_matches_the_cpu(released_policy, vehicle):
    from sfdeploy.control import PolicyController
    from sfdeploy.evaluate import BENCHMARK, evaluate
    from sfdeploy.policy import load_policy

    case = (BENCHMARK[1],)  # figure-eight normal
    cpu = evaluate(PolicyController(released_policy), vehicle, case)[0].summary
    gpu = evaluate(PolicyController(load_policy(released_policy.path, device="cuda")), vehicle, case,
                   device="cuda")[0].summary
    assert gpu.failures == 0 and gpu.mean == pytest.approx(cpu.mean, rel=0.05, abs=2e-3)


@pytest.mark.gpu
def test_gym_env_and_a_sweep_trial_on_the_gpu(vehicle, tmp_path):
    pytest.importorskip("gymnasium")
    from sfdeploy.train.gym import SimpleFlightVectorEnv
    from sfdeploy.train.sweep import SweepSpec, run_trial

    vec = SimpleFlightVectorEnv(8, vehicle=vehicle, overrides=["trajectory_pool=1"], device="cuda", arrays="torch")
    obs, _ = vec.reset(seed=0)
    obs, reward, *_ = vec.step(torch.zeros(8, 4, device="cuda"))
    assert obs.is_cuda and reward.is_cuda
    spec = SweepSpec(name="gpu", grid={"attitude": ["quat"]}, seeds=[0], cases=["figure8 fast"],
                     base={k: yaml.safe_load(v) for k, v in (s.split("=", 1) for s in CURVE + ["total_frames=512"])})
    result = run_trial(spec.trials(tmp_path, device="cuda")[0])
    assert result["error"] is None and result["frames"] == 512 and not math.isnan(result["cases"]["figure8 fast"])


@pytest.mark.gpu
@pytest.mark.skipif(torch.cuda.device_count() < 2, reason="two nccl ranks need two GPUs")
def test_two_nccl_ranks(tmp_path):
    sets = sum((["--set", s] for s in CURVE + ["total_frames=1024"]), [])
    assert main(["train", "-o", str(tmp_path / "ddp"), "--nproc", "2", "--device", "cuda", *sets]) == 0
    assert (tmp_path / "ddp" / "env_state.rank1.pt").is_file()
