import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import TARGET

from ohpl.proxy.agent import DQNConfig, history_csv_path, load_agent, partial_path, read_checkpoint, RunOptions, run_dqn, train
from ohpl.proxy.env import LocalisationEnv
from ohpl.proxy.evaluate import localise
from ohpl.proxy.task import standard_error
from ohpl.proxy.images import save_image

TINY = dict(episodes=4, learning_starts=32, checkpoint_every=2, t_max=20)


def weights(path):
    return read_checkpoint(path)["state_dict"]


def test_checkpoint_round_trip(scene, tmp_path):
    out = tmp_path / "agent.pt"
    agent = train(scene, TARGET, DQNConfig(arch="full", **TINY), out, progress=False)
    loaded = load_agent(out)
    assert loaded.arch == "full" and loaded.config == agent.config
    obs = np.random.default_rng(0).integers(0, 256, (84, 84, 3), dtype=np.uint8)
    assert np.allclose(loaded.q_values(obs), agent.q_values(obs))
    ckpt = torch.load(out, weights_only=True)
    assert ckpt["progress"] == {"episode": 4, "step": ckpt["progress"]["step"], "complete": True}
    assert "resume" not in ckpt and ckpt["metadata"]["git_commit"] and ckpt["metadata"]["versions"]["torch"]
    assert ckpt["metadata"]["torch_threads"] == torch.get_num_threads()
    history = history_csv_path(out).read_text().splitlines()
    assert history[0] == "episode,return,steps,success,final_jaccard,eps,lr,loss,wall_s" and len(history) == 5


@pytest.mark.slow
def test_same_seed_same_numbers(scene, tmp_path):
    a = train(scene, TARGET, DQNConfig(arch="base", seed=7, **TINY), tmp_path / "a.pt", progress=False)
    b = train(scene, TARGET, DQNConfig(arch="base", seed=7, **TINY), tmp_path / "b.pt", progress=False)
    for k, v in weights(tmp_path / "a.pt").items():
        assert torch.equal(v, weights(tmp_path / "b.pt")[k]), k
    hist = [history_csv_path(tmp_path / p).read_text().splitlines() for p in ("a.pt", "b.pt")]
    strip = [[",".join(r.split(",")[:-1]) for r in h] for h in hist]  # all but wall time
    assert strip[0] == strip[1]
    assert a.config == b.config


@pytest.mark.slow
def test_training_flushes_subnormals_and_restores_them_after(scene, tmp_path):
    def doubled_subnormal():
        return float(torch.tensor(1e-40) * 2)

    seen = []

    class Probe(gym.Wrapper):
        def step(self, action):
            seen.append(doubled_subnormal())
            return self.env.step(action)

    run_dqn(Probe(LocalisationEnv(scene, TARGET, t_max=20)), {"kind": "probe"}, DQNConfig(arch="base", **TINY),
            tmp_path / "a.pt", RunOptions(progress=False))
    assert seen and set(seen) == {0.0}
    assert doubled_subnormal() == pytest.approx(2e-40)


@pytest.mark.slow
def test_conv1_maps_survive_training(scene, tmp_path):
    """Zero-centred inputs: with [0, 1] inputs 12 of the 16 maps were dead after these 10 episodes."""
    agent = train(scene, TARGET, DQNConfig(arch="base", episodes=10, t_max=20, learning_starts=32), tmp_path / "a.pt",
                  progress=False)
    env = LocalisationEnv(scene, TARGET)
    states = torch.from_numpy(np.stack([env.reset(seed=s)[0] for s in range(64)]))
    with torch.no_grad():
        maps = torch.relu(agent.net.features[0](agent.net.prepare(states)))
    assert int(maps.flatten(2).any(2).any(0).sum()) >= 12


@pytest.mark.slow
def test_refuses_to_overwrite_and_to_resume_another_task(scene, tmp_path):
    out = tmp_path / "agent.pt"
    train(scene, TARGET, DQNConfig(arch="base", **TINY), out, progress=False)
    before = out.read_bytes()
    with pytest.raises(ValueError, match="exists"):
        train(scene, TARGET, DQNConfig(arch="base", **TINY), out, progress=False)
    with pytest.raises(ValueError, match="another task or config"):
        train(scene, (10, 10, 60), DQNConfig(arch="base", **TINY), out, resume=True, progress=False)
    assert out.read_bytes() == before


@pytest.mark.slow
def test_resume_after_kill_9_gives_the_uninterrupted_result(scene, tmp_path):
    image = tmp_path / "scene.png"
    save_image(image, scene)
    args = [sys.executable, "-m", "ohpl", "train", "--image", str(image), "--box", ",".join(map(str, TARGET)),
            "--arch", "base", "--episodes", "12", "--checkpoint-every", "3", "--seed", "3"]
    subprocess.run(args + ["--out", str(tmp_path / "whole.pt")], check=True, capture_output=True)

    out = tmp_path / "killed.pt"
    proc = subprocess.Popen(args + ["--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    partial = partial_path(out)
    while time.time() < deadline and not (partial.exists() and read_checkpoint(partial)["progress"]["episode"] >= 3):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not out.exists() and not read_checkpoint(partial)["progress"]["complete"], \
        "training finished before it could be killed"
    subprocess.run(args + ["--out", str(out), "--resume"], check=True, capture_output=True)
    assert read_checkpoint(out)["progress"]["complete"] and not partial.exists()
    for k, v in weights(tmp_path / "whole.pt").items():
        assert torch.equal(v, weights(out)[k]), k
    assert [",".join(r.split(",")[:-1]) for r in history_csv_path(out).read_text().splitlines()] == \
        [",".join(r.split(",")[:-1]) for r in history_csv_path(tmp_path / "whole.pt").read_text().splitlines()]
    assert not list(Path(tmp_path).glob(".*.tmp")), "a temporary checkpoint was left behind"


@pytest.mark.slow
def test_short_training_beats_random(scene, tmp_path):
    config = DQNConfig(arch="base", episodes=120, learning_starts=200, target_update=200, eps_anneal=0.6)
    agent = train(scene, TARGET, config, tmp_path / "agent.pt", progress=False)
    trained = localise(agent, scene, TARGET, trials=30, seed=99)["success"]["0.8"]["success"]
    random = localise("random", scene, TARGET, trials=30, seed=99)["success"]["0.8"]["success"]
    assert trained >= random + 0.3, (trained, random)


def test_oracle_and_standard_error(scene):
    oracle = localise("oracle", scene, TARGET, trials=100, seed=0)
    assert oracle["success"]["0.8"]["success"] >= 0.99
    assert standard_error(0.5, 100) == pytest.approx(0.05)
    assert standard_error(1.0, 24) == 0.0
    assert standard_error(0.875, 24) == pytest.approx(0.0675, abs=1e-4)  # the paper's 87.5 (6.8)


def test_config_rejects_unknown_keys():
    with pytest.raises(ValueError, match="unknown DQN parameter.*gama"):
        DQNConfig.from_dict({"gama": 0.9})
    with pytest.raises(ValueError, match="rms_alpha must be in"):
        DQNConfig(rms_alpha=1.0)
    with pytest.raises(ValueError, match="rms_eps positive"):
        DQNConfig(rms_eps=0)


def test_devices_resolve_and_cuda_without_a_gpu_is_refused(monkeypatch):
    from ohpl.proxy.agent import resolve_device

    assert resolve_device("cpu") == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    with pytest.raises(ValueError, match="sees no CUDA GPU"):
        resolve_device("cuda")
    with pytest.raises(ValueError, match="unknown device 'gpu0'; valid: auto, cpu, cuda"):
        resolve_device("gpu0")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("auto") == torch.device("cuda")


def tensors(obj):
    if isinstance(obj, torch.Tensor):
        yield obj
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from tensors(v)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            yield from tensors(v)


@pytest.mark.slow
def test_checkpoints_hold_cpu_tensors_and_load_on_any_device(scene, tmp_path, monkeypatch):
    import ohpl.proxy.agent

    monkeypatch.setattr(ohpl.proxy.agent, "_remove_partial", lambda partial: None)  # keep the resume checkpoint
    out = tmp_path / "agent.pt"
    train(scene, TARGET, DQNConfig(arch="full", **TINY), out, progress=False, device="cpu")
    for path in (out, partial_path(out)):
        ckpt = torch.load(path, weights_only=True)  # no map_location: each tensor where it was saved
        found = list(tensors(ckpt))
        assert found and all(t.device.type == "cpu" for t in found), path
        assert ckpt["metadata"]["device"] == "cpu"
    assert "optimiser" in read_checkpoint(partial_path(out))["resume"]
    on_meta = load_agent(out, device="meta")
    assert on_meta.device == torch.device("meta")
    assert all(p.device.type == "meta" for p in on_meta.net.parameters())


@pytest.mark.slow
@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the refusal on a machine without CUDA")
def test_cli_refuses_cuda_without_a_gpu(scene, tmp_path):
    from test_cli import assert_one_line_error, ohpl

    save_image(tmp_path / "scene.png", scene)
    res = ohpl("train", "--image", tmp_path / "scene.png", "--box", ",".join(map(str, TARGET)), "--out",
               tmp_path / "a.pt", "--device", "cuda")
    assert_one_line_error(res, "device 'cuda' requested", "no CUDA GPU")
    assert not (tmp_path / "a.pt").exists()
