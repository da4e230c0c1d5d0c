"""The proxy corruption study (paper Fig. 5): localisation success against the overlap threshold on
the test images, original and corrupted.

Conditions: ``original``, ``blur K`` (Gaussian blur, kernel K), ``noise V`` (Gaussian noise,
variance V) corrupt the left-lit test images of the 9 starts; ``light right`` and ``light above``
use the test images captured under those lights. Each image has its own target box (the goal
view projected into it). Each trial is one rollout of ``t_max`` steps with no early stop from a
seeded start box containing the target, the RoI kept inside the image (``margin=0``, the
paper's proxy, as in ``ohpl.proxy.evaluate``); its max Jaccard gives the success at every threshold
(``ohpl.proxy.task.is_success``: J above it).
The trials of one image run in lockstep so the agent sees them as one batch.
"""

from __future__ import annotations

import numpy as np
import torch

from ohpl.proxy.defaults import DEFAULT_START_BOX
from ohpl.proxy.env import LocalisationEnv
from ohpl.proxy.evaluate import THRESHOLDS, start_boxes
from ohpl.proxy.images import gaussian_blur, gaussian_noise, load_image
from ohpl.proxy.task import STARTS, T_MAX, is_success


def conditions(blur_kernels=(7, 15), noise_variances=(10, 20), lights=("right", "above")) -> list[str]:
    return (["original"] + [f"blur {k}" for k in blur_kernels] + [f"noise {v:g}" for v in noise_variances]
            + [f"light {lit}" for lit in lights])


def condition_image(test: dict, condition: str, start: str, rng: np.random.Generator):
    """The test image (and its box) of ``start`` under ``condition``; ``test`` maps
    ``<START>_<LIGHT>`` to ``(path, box)`` as in ``ohpl.study.stages.capture.load_capture``."""
    kind, _, arg = condition.partition(" ")
    light = arg if kind == "light" else "left"
    path, box = test[f"{start}_{light}"]
    image = load_image(path)
    if kind == "blur":
        image = gaussian_blur(image, int(arg))
    elif kind == "noise":
        image = gaussian_noise(image, float(arg), rng)
    elif kind not in ("original", "light"):
        raise ValueError(f"unknown condition {condition!r}")
    return image, box


def max_jaccards(agent, image, box, trials: int, seed: int, t_max: int = T_MAX,
                 start_box: str = DEFAULT_START_BOX) -> np.ndarray:
    """Max Jaccard of each of ``trials`` full-length rollouts (seeded start boxes of ``start_box``'s
    distribution, ``ohpl.proxy.starts``), run in lockstep."""
    envs = [LocalisationEnv(image, box, t_max=t_max, terminate_on_success=False, margin=0) for _ in range(trials)]
    starts = start_boxes(envs[0].image.shape, envs[0].target, trials, seed, start_box)
    obs, best = [], np.zeros(trials)
    for i, (env, b) in enumerate(zip(envs, starts)):
        o, info = env.reset(seed=seed + i, options={"box": b})
        obs.append(o)
        best[i] = info["jaccard"]
    net = agent.net
    for _ in range(t_max):
        with torch.inference_mode():
            actions = net(torch.from_numpy(np.stack(obs))).argmax(1).tolist()
        obs = []
        for i, (env, a) in enumerate(zip(envs, actions)):
            o, _, _, _, info = env.step(int(a))
            obs.append(o)
            best[i] = max(best[i], info["jaccard"])
    return best


def run(agents: dict, test: dict, object_name: str, conds=None, trials: int = 10, seed: int = 0, **rollout):
    """One row per (arch, condition, start, trial, threshold of ``THRESHOLDS``) with ``hit``: the
    trial's max J is above the threshold.

    ``agents``: ``{arch: Agent}``; ``test``: the capture's test images (``load_capture()["test"]``);
    ``rollout``: ``max_jaccards``' ``t_max`` and ``start_box``."""
    import pandas as pd  # deferred: pandas is slow to import, and only the study's runs need it

    rows = []
    for ci, cond in enumerate(conds or conditions()):
        for si, start in enumerate(STARTS):
            rng = np.random.default_rng([seed, ci, si])  # the same noise for every arch
            image, box = condition_image(test, cond, start, rng)
            for arch, agent in agents.items():
                best = max_jaccards(agent, image, box, trials, seed + 1000 * si, **rollout)
                cell = {"object": object_name, "arch": arch, "condition": cond, "start": start}
                rows += [{**cell, "trial": k, "threshold": float(t), "max_jaccard": float(j),
                          "hit": int(is_success(j, t))} for k, j in enumerate(best) for t in THRESHOLDS]
    return pd.DataFrame(rows)

