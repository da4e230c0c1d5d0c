"""The peer trainer beside ohpl's (``ohpl bench --peer sb3``): stable-baselines3's DQN on the same
proxy env (the trainer's margin), the same Mnih-2013 network (``QNetwork("base")``: the same
convs behind the same zero-centred input, ``net_arch=[256]`` for the same head), RMSprop with the
same settings, the same replay, batch, gamma, target sync, learning start and gradient clip, and
ohpl's step count as its budget; one thread, one process, one after the other.

Left as each library does it: SB3 anneals epsilon linearly (ohpl: exponentially, over the same
half of training) and decays the learning rate along the steps (ohpl: per episode, the same
overall factor). Both are scored by ``ohpl.proxy.evaluate.localise`` (J > 0.8 over seeded starts).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import torch

from ohpl.proxy.agent import DQNConfig, load_agent, train
from ohpl.proxy.env import TRAIN_MARGIN, LocalisationEnv
from ohpl.proxy.evaluate import localise
from ohpl.proxy.images import check_box, load_image, parse_box
from ohpl.proxy.network import INPUT_CENTRE, QNetwork

PEERS = ("sb3",)
INSTALL = "pip install 'stable-baselines3==2.9.2' (the 'peer' extra: pip install 'ohpl[peer]')"
DEFAULT_CAPTURE = Path(__file__).resolve().parents[2] / "results" / "paper" / "capture" / "mug"


def check_peer(name: str) -> None:
    """Refuse an unknown peer, or one whose library is not installed, with how to install it."""
    if name not in PEERS:
        raise ValueError(f"unknown peer {name!r}; valid: {', '.join(PEERS)}")
    try:  # deferred: stable-baselines3 is optional
        import stable_baselines3  # noqa: F401
    except ImportError:
        raise ValueError(f"--peer sb3 needs stable-baselines3, which is not installed: {INSTALL}") from None


def _sb3_model(env, config, total_steps: int):
    from stable_baselines3 import DQN  # deferred: stable-baselines3 is optional (check_peer)
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor  # deferred: see DQN


    class MnihFeatures(BaseFeaturesExtractor):
        """QNetwork("base")'s convs; SB3 hands them (N, 3, 84, 84) in [0, 1] (normalize_images)."""

        def __init__(self, observation_space):
            super().__init__(observation_space, features_dim=32 * 9 * 9)
            self.features = QNetwork("base").features

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.features(x - INPUT_CENTRE)

    per_step = config.lr_decay ** (config.episodes / total_steps)  # the same overall decay, spread on steps
    return DQN(
        "CnnPolicy", env, seed=config.seed, device="cpu", verbose=0,
        learning_rate=lambda remaining: config.lr * per_step ** ((1 - remaining) * total_steps),
        buffer_size=config.replay_size, learning_starts=config.learning_starts, batch_size=config.batch_size,
        gamma=config.gamma, train_freq=1, gradient_steps=1, target_update_interval=config.target_update,
        exploration_fraction=config.eps_anneal, exploration_initial_eps=config.eps_start,
        exploration_final_eps=config.eps_end, max_grad_norm=config.grad_clip,
        policy_kwargs={"features_extractor_class": MnihFeatures, "net_arch": [256], "normalize_images": True,
                       "optimizer_class": torch.optim.RMSprop,
                       "optimizer_kwargs": {"alpha": config.rms_alpha, "eps": config.rms_eps}},
    )


def compare(name: str = "sb3", capture=DEFAULT_CAPTURE, episodes: int = 200, seed: int = 0,
            trials: int = 100) -> dict:
    """Train ohpl's base DQN for ``episodes`` episodes, then the peer for the same number of steps,
    on ``capture``'s image and target; wall time per 1,000 steps, final proxy success, ratios."""

    check_peer(name)
    capture = Path(capture)
    image = load_image(capture / "image.png")
    box = check_box(parse_box(str(capture / "target.json")), image.shape)
    config = DQNConfig(arch="base", episodes=int(episodes), seed=seed, checkpoint_every=int(episodes))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            train(image, box, config, Path(tmp) / "agent.pt", progress=False, margin=TRAIN_MARGIN)
            ohpl_s = time.perf_counter() - t
            agent = load_agent(Path(tmp) / "agent.pt")
        steps = agent.metadata["progress"]["step"]
        env = LocalisationEnv(image, box, t_max=config.t_max, margin=TRAIN_MARGIN)
        model = _sb3_model(env, config, steps)
        t = time.perf_counter()
        model.learn(total_timesteps=steps)
        peer_s = time.perf_counter() - t
    finally:
        torch.set_num_threads(threads)

    def peer_policy(obs, info=None):
        return int(model.predict(obs, deterministic=True)[0])

    score = lambda policy: localise(policy, image, box, trials=trials, seed=seed)["success"]["0.8"]["success"]
    return {"peer": name, "peer_episodes": int(episodes), "peer_steps": steps,
            "peer_ohpl_s_per_1k_steps": 1000 * ohpl_s / steps, f"peer_{name}_s_per_1k_steps": 1000 * peer_s / steps,
            f"peer_{name}_over_ohpl_time": peer_s / ohpl_s,
            "peer_ohpl_success": score(agent), f"peer_{name}_success": score(peer_policy)}
