"""``ohpl bench``: performance figures (the machines are noisy: compare ratios within one run)."""

from __future__ import annotations

import time

import numpy as np
import torch

from ohpl import fused_filter
from ohpl.agent import DQNConfig, _update
from ohpl.network import FILTER_IMPLS, QNetwork, default_filter_impl


def _per_call_s(fn, seconds: float = 1.0, min_calls: int = 5) -> float:
    fn()  # warm up
    n, t0 = 0, time.perf_counter()
    while n < min_calls or time.perf_counter() - t0 < seconds:
        fn()
        n += 1
    return (time.perf_counter() - t0) / n


def env_steps_per_s(seconds: float = 2.0) -> float:
    """Localisation env steps per second on one core, random actions, resets included."""
    import cv2

    from ohpl.env import LocalisationEnv

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        image = np.random.default_rng(0).integers(0, 256, (360, 360, 3), dtype=np.uint8)
        env = LocalisationEnv(image, (150, 140, 90))
        env.reset(seed=0)
        rng = np.random.default_rng(0)

        def step():
            if any(env.step(int(rng.integers(7)))[2:4]):
                env.reset()

        return 1.0 / _per_call_s(step, seconds, 100)
    finally:
        cv2.setNumThreads(threads)


def _update_fn(arch: str, filter_impl: str | None = None):
    """One DQN update (batch 32: online forward + backward, target forward, RMSprop step)."""
    torch.manual_seed(0)
    q, q_target = QNetwork(arch, filter_impl=filter_impl), QNetwork(arch, filter_impl=filter_impl)
    config = DQNConfig(arch=arch)
    optimiser = torch.optim.RMSprop(q.parameters(), lr=config.lr)
    g = torch.Generator().manual_seed(0)
    obs = torch.randint(0, 256, (32, 84, 84, 3), dtype=torch.uint8, generator=g)
    batch = (obs, torch.randint(0, 7, (32,), generator=g), torch.rand(32, generator=g), obs.flip(0), torch.zeros(32))
    return lambda: _update(q, q_target, optimiser, batch, config)


def update_ms(variants: dict[str, tuple[str, str | None]], rounds: int = 5, seconds: float = 0.4) -> dict[str, float]:
    """Median ms per update of each (arch, filter_impl), measured in interleaved rounds so that
    the machine's drift hits every variant alike."""
    fns = {name: _update_fn(*variant) for name, variant in variants.items()}
    times = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            times[name].append(1000 * _per_call_s(fn, seconds))
    return {name: float(np.median(t)) for name, t in times.items()}


def act_ms(arch: str, seconds: float = 1.0) -> float:
    net = QNetwork(arch).eval()
    obs = torch.zeros(1, 84, 84, 3, dtype=torch.uint8)

    def act():
        with torch.inference_mode():
            net(obs).argmax()

    return 1000 * _per_call_s(act, seconds)


def bench(robot: bool = True) -> dict:
    out = {"torch_threads": torch.get_num_threads(), "env_steps_per_s_1core": env_steps_per_s()}
    impls = [i for i in FILTER_IMPLS if i != "fused" or fused_filter.available()[0]]
    variants = {"update_ms_base": ("base", None)} | {f"update_ms_full_{i}": ("full", i) for i in impls}
    out.update(update_ms(variants))
    default = default_filter_impl()
    out["update_ms_full"] = out[f"update_ms_full_{default}"]
    out["full_over_base"] = out["update_ms_full"] / out["update_ms_base"]
    out["filter_impl"] = default
    out["act_ms_base"], out["act_ms_full"] = act_ms("base"), act_ms("full")
    if robot:
        from ohpl.robot.bench import robot_bench

        out.update(robot_bench())
    return {k: round(v, 3) if isinstance(v, float) else v for k, v in out.items()}
