"""``ohpl bench``: performance figures (the machines are noisy: compare ratios within one run)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from contextlib import contextmanager, nullcontext

import cv2
import numpy as np
import torch

from ohpl.proxy import fused_filter, numba_filter
from ohpl.proxy.agent import DQNConfig, _update
from ohpl.proxy.batch_augment import BatchAugment
from ohpl.proxy.defaults import BATCH_AUGMENTS
from ohpl.proxy.env import LocalisationEnv
from ohpl.proxy.network import FILTER_IMPLS, QNetwork, default_filter_impl, fallback_impl


def _per_call_s(fn, seconds: float = 1.0, min_calls: int = 5) -> float:
    fn()  # warm up
    n, t0 = 0, time.perf_counter()
    while n < min_calls or time.perf_counter() - t0 < seconds:
        fn()
        n += 1
    return (time.perf_counter() - t0) / n


def env_steps_per_s(seconds: float = 0.5, rounds: int = 5) -> float:
    """Localisation env steps per second on one core, random actions, resets included: the median
    of ``rounds`` runs of ``seconds`` each."""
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

        return float(np.median([1.0 / _per_call_s(step, seconds, 100) for _ in range(rounds)]))
    finally:
        cv2.setNumThreads(threads)


def _update_fn(arch: str, filter_impl: str | None = None, batch_augment: str | None = None):
    """One DQN update (batch 32: online forward + backward, target forward, RMSprop step), with
    ``batch_augment``'s views of the batch (``ohpl.proxy.batch_augment``) where given."""
    torch.manual_seed(0)
    q, q_target = QNetwork(arch, filter_impl=filter_impl), QNetwork(arch, filter_impl=filter_impl)
    config = DQNConfig(arch=arch, batch_augment=batch_augment)
    optimiser = torch.optim.RMSprop(q.parameters(), lr=config.lr)
    g = torch.Generator().manual_seed(0)
    obs = torch.randint(0, 256, (32, 84, 84, 3), dtype=torch.uint8, generator=g)
    batch = (obs, torch.randint(0, 7, (32,), generator=g), torch.rand(32, generator=g), obs.flip(0), torch.zeros(32))
    augment = None
    if batch_augment is not None:  # SVEA's overlays are cut from an image: a random one stands in for I
        image = np.random.default_rng(0).integers(0, 256, (360, 360, 3), dtype=np.uint8)
        augment = BatchAugment(batch_augment, image, (120, 120, 120), 0)
    return lambda: _update(q, q_target, optimiser, batch, config, augment)


def update_rounds(variants: dict[str, tuple], rounds: int = 5, seconds: float = 0.4) -> dict[str, list[float]]:
    """ms per update of each (arch, filter_impl[, batch_augment]) in each of ``rounds``
    interleaved rounds, so that the machine's drift hits every variant alike."""
    fns = {name: _update_fn(*variant) for name, variant in variants.items()}
    times = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            times[name].append(1000 * _per_call_s(fn, seconds))
    return times


def _medians(times: dict[str, list[float]]) -> dict[str, float]:
    return {name: float(np.median(t)) for name, t in times.items()}


def update_ms(variants: dict[str, tuple], rounds: int = 5, seconds: float = 0.4) -> dict[str, float]:
    """Median ms per update of each variant over ``update_rounds``."""
    return _medians(update_rounds(variants, rounds, seconds))


def _ratio(times: dict[str, list[float]], name: str, over: str) -> float:
    """The median over rounds of one variant's time over another's in the same round."""
    return float(np.median(np.divide(times[name], times[over])))


def _conv_flops(conv: torch.nn.Conv2d, out_hw: tuple[int, int]) -> int:
    """Multiply-adds of one image through ``conv``, times 2."""
    return 2 * conv.out_channels * out_hw[0] * out_hw[1] * conv.in_channels * conv.kernel_size[0] * conv.kernel_size[1]


def filter_parts(batch: int = 32, seconds: float = 0.5) -> dict:
    """The dynamic filter's forward and forward + backward at ``batch`` states (ms, and GFLOP/s of
    its convs' multiply-adds), beside the base network's two convs on the same states and a
    square matrix product (the core's practical peak); medians of interleaved rounds."""
    torch.manual_seed(0)
    net, base = QNetwork("full"), QNetwork("base")
    states = torch.randint(0, 256, (batch, 84, 84, 3), dtype=torch.uint8)
    x = QNetwork.prepare(states)
    conv = _conv_flops(net.filter.convs[0], (84, 84))
    filter_fwd = batch * (len(net.filter.convs) * conv + _conv_flops(net.filter.out, (84, 84)))
    filter_bwd = batch * (2 * len(net.filter.convs) - 1) * conv  # weight gradients; input gradients but the first's
    conv1, conv2 = base.features[0], base.features[2]
    base_fwd = batch * (_conv_flops(conv1, (20, 20)) + _conv_flops(conv2, (9, 9)))
    base_bwd = batch * (_conv_flops(conv1, (20, 20)) + 2 * _conv_flops(conv2, (9, 9)))  # no input gradient for conv1
    a = torch.rand(512, 512)

    def filter_forward():
        with torch.no_grad():
            net.filter(x)

    def filter_both():
        net.filter(x).sum().backward()

    def base_forward():
        with torch.no_grad():
            base.features(x)

    def base_both():
        base.features(x).sum().backward()

    fns = {"filter_forward": filter_forward, "filter_forward_backward": filter_both, "base_convs_forward": base_forward,
           "base_convs_forward_backward": base_both, "matmul_512": lambda: a @ a}
    ms = {name: [] for name in fns}
    for _ in range(3):
        for name, fn in fns.items():
            ms[name].append(1000 * _per_call_s(fn, seconds))
    ms = {name: float(np.median(t)) for name, t in ms.items()}
    flops = {"filter_forward": filter_fwd, "filter_forward_backward": filter_fwd + filter_bwd,
             "base_convs_forward": base_fwd, "base_convs_forward_backward": base_fwd + base_bwd,
             "matmul_512": 2 * 512 ** 3}
    out = {f"{name}_ms": t for name, t in ms.items() if name != "matmul_512"}
    out |= {f"{name}_gflops": flops[name] / ms[name] / 1e6 for name in ms}
    return out


def act_ms(arch: str, seconds: float = 1.0) -> float:
    net = QNetwork(arch).eval()
    obs = torch.zeros(1, 84, 84, 3, dtype=torch.uint8)

    def act():
        with torch.inference_mode():
            net(obs).argmax()

    return 1000 * _per_call_s(act, seconds)


SPIN = "import sys, time\nend = time.monotonic() + float(sys.argv[1])\nwhile time.monotonic() < end:\n    pass\n"


@contextmanager
def busy_core(limit_s: float = 300.0):
    """A pure-Python spin loop in another process: it holds one core until the block ends
    (killed then), and stops by itself after ``limit_s`` whatever happens to this process."""
    proc = subprocess.Popen([sys.executable, "-c", SPIN, str(limit_s)], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(0.2)  # let it start spinning
        yield proc
    finally:
        proc.kill()
        proc.wait()


def beside_load(rounds: int = 3, seconds: float = 0.4, robot: bool = True) -> dict:
    """The update (base and full) and a 50-step reach episode, timed quiet and beside a busy
    process holding one core, in interleaved rounds; medians and the slowdown ratios."""
    timers = {"update_ms_base": _timer(_update_fn("base"), seconds),
              "update_ms_full": _timer(_update_fn("full"), seconds)}
    env = None
    if robot:
        from ohpl.robot.bench import reach_episode_s  # pybullet loads only for the robot figures
        from ohpl.robot.env import ReachEnv  # as above

        env = ReachEnv("mug")
        timers["reach_episode_s"] = lambda: reach_episode_s(env)
    times = {(name, busy): [] for name in timers for busy in (False, True)}
    try:
        for _ in range(rounds):
            for busy in (False, True):
                with busy_core() if busy else nullcontext():
                    for name, timer in timers.items():
                        times[name, busy].append(timer())
    finally:
        if env is not None:
            env.close()
    out = {"beside_load_cpus": os.cpu_count(), "beside_load_threads": torch.get_num_threads()}
    for name in timers:
        quiet, loaded = float(np.median(times[name, False])), float(np.median(times[name, True]))
        out |= {f"beside_load_{name}_quiet": quiet, f"beside_load_{name}_busy": loaded,
                f"beside_load_{name}_slowdown": loaded / quiet}
    return out


def _timer(fn, seconds: float):
    return lambda: 1000 * _per_call_s(fn, seconds)


def scratch_parts(object="mug", n: int = 20) -> dict:
    """One Scratch step part by part (ms): the update (base, full), the act (a forward pass), the
    IK move, the render, the observation; and the levers: rendering at 84x84 (its time, and its
    pixel difference on every object's starts and lights), and a render overlapping an update in
    two threads."""
    # pybullet loads only for the robot figures
    from ohpl.robot.bench import overlap, small_render_difference, step_parts
    from ohpl.robot.env import ReachEnv  # as above

    out = update_ms({"scratch_update_ms_base": ("base", None), "scratch_update_ms_full": ("full", None)}, rounds=3)
    out["scratch_act_ms_full"] = act_ms("full", 0.5)
    env = ReachEnv(object)
    try:
        out |= step_parts(env, n)
        for arch in ("base", "full"):
            out["scratch_step_ms_" + arch] = (out[f"scratch_update_ms_{arch}"] + out["scratch_env_step_ms"]
                                              + out["scratch_act_ms_full"])
        out["scratch_render_84_speedup"] = out["scratch_render_ms"] / out["scratch_render_84_ms"]
        out |= overlap(env, _update_fn("full"), n // 2)
    finally:
        env.close()
    return out | small_render_difference()


def baseline_parts() -> dict:
    """The field's baselines' update beside OHPL-full's, in the same interleaved rounds: DrQ's
    random shift and SVEA's clean-plus-overlaid batch (``ohpl.proxy.batch_augment``)."""
    variants = {"update_ms_full": ("full", None)} | {f"update_ms_{b}": ("full", None, b) for b in BATCH_AUGMENTS}
    times = update_ms(variants, rounds=3)
    return {**{k: v for k, v in times.items() if k != "update_ms_full"},
            **{f"{b}_over_full": times[f"update_ms_{b}"] / times["update_ms_full"] for b in BATCH_AUGMENTS}}


def bench(robot: bool = True, beside: bool = False, parts: bool = False, peer: str | None = None,
          peer_episodes: int = 200) -> dict:
    """The figures of ``ohpl bench``; ``beside``, ``parts`` and ``peer`` add the optional groups."""
    out = {"torch_threads": torch.get_num_threads(), "env_steps_per_s_1core": env_steps_per_s()}
    built = {"fused": fused_filter.available()[0], "numba": numba_filter.available()[0]}
    impls = [i for i in FILTER_IMPLS if built.get(i, True)]
    variants = {"update_ms_base": ("base", None)} | {f"update_ms_full_{i}": ("full", i) for i in impls}
    times = update_rounds(variants, rounds=7)
    out.update(_medians(times))
    default, fallback = default_filter_impl(), fallback_impl()
    out["update_ms_full"] = out[f"update_ms_full_{default}"]
    out["full_over_base"] = _ratio(times, f"update_ms_full_{default}", "update_ms_base")  # per round: drift cancels
    out["filter_impl"], out["fallback_impl"] = default, fallback
    out["update_ms_full_fallback"] = out[f"update_ms_full_{fallback}"]  # what runs without a C compiler
    out["fallback_over_base"] = _ratio(times, f"update_ms_full_{fallback}", "update_ms_base")
    out["act_ms_base"], out["act_ms_full"] = act_ms("base"), act_ms("full")
    out.update(filter_parts())
    if robot:
        from ohpl.robot.bench import robot_bench  # pybullet loads only for the robot figures

        out.update(robot_bench())
    if beside:
        out.update(beside_load(robot=robot))
    if parts:
        out.update(baseline_parts())
    if parts and robot:
        out.update(scratch_parts())
    if peer is not None:
        from ohpl.proxy.peer import compare  # the peer, with stable-baselines3, only when asked for

        out.update(compare(peer, episodes=peer_episodes))
    out["loadavg"] = os.getloadavg()[0]
    return {k: round(v, 3) if isinstance(v, float) else v for k, v in out.items()}
