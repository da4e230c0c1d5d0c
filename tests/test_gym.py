"""The two envs through gymnasium's registry: ``gymnasium.make`` by id, the checker, ``is_success``."""

import subprocess
import sys

import gymnasium
import pytest
from conftest import TARGET
from gymnasium.utils.env_checker import check_env

import ohpl  # noqa: F401  registers the ids
from ohpl.proxy.env import TRAIN_MARGIN, LocalisationEnv
from ohpl.robot.env import ReachEnv
from ohpl.proxy.task import T_MAX, reward


def test_importing_ohpl_registers_both_ids_without_torch_or_pybullet():
    code = ("import sys, gymnasium, ohpl; print(sorted(i for i in gymnasium.registry if i.startswith('ohpl/'))); "
            "print(sorted(m for m in ('torch', 'pybullet', 'cv2') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[:2] == ["['ohpl/Localisation-v0', 'ohpl/Reach-v0']", "[]"]
    for env_id in ("ohpl/Localisation-v0", "ohpl/Reach-v0"):
        assert gymnasium.spec(env_id).max_episode_steps is None  # the envs truncate themselves


@pytest.mark.parametrize("t_max", [T_MAX, 80])
def test_make_localisation_runs_its_own_t_max(scene, t_max):
    env = gymnasium.make("ohpl/Localisation-v0", image=scene, target_box=TARGET, t_max=t_max)
    env.reset(seed=0, options={"box": (0, 0, 360)})
    steps = 0
    while True:
        steps += 1
        *_, terminated, truncated, _ = env.step(6)  # no-op: never succeeds from here
        if terminated or truncated:
            break
    assert steps == t_max and truncated and not terminated


def test_make_localisation_passes_check_env_and_reports_is_success(scene):
    env = gymnasium.make("ohpl/Localisation-v0", image=scene, target_box=TARGET)
    assert isinstance(env.unwrapped, LocalisationEnv) and env.unwrapped.render_mode is None
    assert env.unwrapped.margin == TRAIN_MARGIN  # the task `ohpl train` learns
    check_env(env.unwrapped)  # render check included: rgb_array is the one mode
    _, info = env.reset(seed=0, options={"box": (TARGET[0] - 4, TARGET[1], TARGET[2])})  # J = 0.905
    assert info["is_success"] is True
    _, r, terminated, truncated, info = env.step(6)  # no-op: stays on the target
    assert info["is_success"] and terminated and not truncated and r == 1.0
    _, info = env.reset(seed=0, options={"box": (0, 0, 360)})
    assert info["is_success"] is False
    for t in range(T_MAX):
        _, _, terminated, truncated, info = env.step(6)  # no-op: never succeeds
        assert not info["is_success"] and not terminated and truncated == (t == T_MAX - 1)
    drawn = gymnasium.make("ohpl/Localisation-v0", image=scene, target_box=TARGET, render_mode="rgb_array")
    drawn.reset(seed=0)
    assert drawn.render().shape == scene.shape
    with pytest.raises(ValueError, match="unknown render_mode"):
        LocalisationEnv(scene, TARGET, render_mode="human")


def test_make_reach_passes_check_env_with_success_alias():
    env = gymnasium.make("ohpl/Reach-v0", object="mug", mode="static", renderer="tiny")
    try:
        assert isinstance(env.unwrapped, ReachEnv) and env.unwrapped.mode == "static"
        check_env(env.unwrapped, skip_render_check=True)
        _, info = env.reset(seed=0)
        assert not info["is_success"] and info["success"] == info["is_success"]
        forward = [robot for _, robot in ohpl.ACTIONS].index("move_forward")
        steps, terminated = 0, False
        while not terminated:
            _, r, terminated, truncated, info = env.step(forward)
            steps += 1
            assert info["is_success"] == info["success"] == terminated and not truncated
            assert r == reward(info["jaccard"])  # the proxy's reward, of the view Jaccard
        assert r == 1.0 and steps == 29  # the target area begins 0.035 m behind the goal
    finally:
        env.close()


VEC = """
import json, sys, numpy as np, gymnasium as gym, ohpl
env_id, kwargs = sys.argv[1], json.loads(sys.argv[2])
if "target_box" in kwargs:
    kwargs["image"] = np.random.default_rng(0).integers(0, 256, (360, 360, 3), dtype=np.uint8)
envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="async", **kwargs)
obs, info = envs.reset(seed=0)
for _ in range(3):
    obs, reward, terminated, truncated, info = envs.step(np.array([4, 0]))
print(json.dumps({"shape": list(obs.shape), "renderers": list(envs.get_attr("renderer")) if "object" in kwargs else []}))
envs.close()
"""


@pytest.mark.parametrize("env_id, kwargs", [pytest.param("ohpl/Reach-v0", {"object": "mug", "mode": "moving"},
                                                         marks=pytest.mark.slow),
                                            ("ohpl/Localisation-v0", {"target_box": [150, 130, 80]})])
def test_make_vec_async_resets_and_steps_within_a_minute(env_id, kwargs):
    import json

    out = subprocess.run([sys.executable, "-c", VEC, env_id, json.dumps(kwargs)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.splitlines()[-1])
    assert res["shape"] == [2, 84, 84, 3]
    if "object" in kwargs:  # the workers draw with the renderer a process of their own gets
        env = ReachEnv("mug")
        try:
            assert res["renderers"] == [env.renderer] * 2
        finally:
            env.close()


def test_a_process_forked_after_egl_started_falls_back_instead_of_hanging(monkeypatch):
    from ohpl.robot.sim import Sim

    monkeypatch.setattr(Sim, "_egl_started", True)
    monkeypatch.setattr(Sim, "_egl_forked", False)
    monkeypatch.setattr(Sim, "_egl_client", None)
    Sim._after_fork_in_child()  # as os.fork runs it in the child
    sim = Sim("auto")
    try:
        assert sim.renderer == "tiny"
    finally:
        sim.close()
    with pytest.raises(ValueError, match="forked from one that had started EGL.*spawn"):
        Sim("egl")
