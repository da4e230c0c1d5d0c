"""DQN (Mnih et al. 2013) for the proxy task: one readable training loop, one config dataclass.

Until training is complete, a checkpoint (weights, config, metadata and what a resume needs:
optimiser, replay, RNG states, counters) and its history are written atomically every
``checkpoint_every`` episodes to ``<name>.partial.pt`` and ``<name>.partial.history.csv``; the
finished agent (a few MB, no resume state) then goes to ``<name>.pt`` and ``<name>.history.csv``
and the partial files are removed. Loading uses ``weights_only=True``.
"""

from __future__ import annotations

import hashlib
import pickle
import time
import zipfile
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F
from tqdm.auto import tqdm

from ohpl import N_ACTIONS, STATE_SIZE
from ohpl import progress as study_progress
from ohpl.provenance.bounded import check_file
from ohpl.provenance.code_digest import module_digest
from ohpl.provenance.layout import history_csv_path, partial_path
from ohpl.provenance.manifest import atomic_write, provenance, write_text
from ohpl.proxy.augment import settings as augment_settings
from ohpl.proxy.batch_augment import BatchAugment, check_batch_augment
from ohpl.proxy.defaults import CHECKPOINT_EVERY, DEFAULT_START_BOX, EPISODES
from ohpl.proxy.env import TRAIN_MARGIN, LocalisationEnv
from ohpl.proxy.network import ARCHS, QNetwork
from ohpl.proxy.starts import check_start_box
from ohpl.proxy.task import T_MAX

FORMAT = "ohpl-agent/2"  # 2: zero-centred inputs (QNetwork.prepare); a format-1 agent must be trained again
LEGACY_START_BOX = "any"  # an agent whose config names no start boxes was trained from any box (ohpl.proxy.starts)
HISTORY_COLUMNS = ("episode", "return", "steps", "success", "final_jaccard", "eps", "lr", "loss", "wall_s")


@dataclass
class DQNConfig:
    arch: str = "full"
    episodes: int = EPISODES
    t_max: int = T_MAX
    gamma: float = 0.85
    lr: float = 1e-3
    lr_decay: float = 0.999  # per episode (exponential)
    rms_alpha: float = 0.95  # RMSprop's squared-gradient decay: DQN's (Mnih et al. 2015); PyTorch's 0.99
    rms_eps: float = 1e-8  # left some agents stuck on one action. DQN's floor 0.01 froze the filter
    batch_size: int = 32
    replay_size: int = 5000
    learning_starts: int = 200  # transitions stored before the first update (the paper gives none)
    target_update: int = 200  # steps between target-network syncs (the paper gives none)
    start_box: str = DEFAULT_START_BOX  # the proxy episodes' start boxes (ohpl.proxy.starts; Scratch has none)
    batch_augment: str | None = None  # the field's baselines: drq or svea (ohpl.proxy.batch_augment)
    eps_start: float = 0.95
    eps_end: float = 0.05
    eps_anneal: float = 0.5  # fraction of the episodes over which eps decays exponentially to eps_end
    grad_clip: float = 10.0
    checkpoint_every: int = CHECKPOINT_EVERY  # episodes
    seed: int = 0

    def __post_init__(self):
        if self.arch not in ARCHS:
            raise ValueError(f"arch must be one of {', '.join(ARCHS)}, got {self.arch!r}")
        check_start_box(self.start_box)
        check_batch_augment(self.batch_augment)
        for name in ("episodes", "t_max", "batch_size", "replay_size", "target_update", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2**32:
            raise ValueError(f"seed must be an integer from 0 to {2**32 - 1}, got {self.seed!r}")
        if not 0 < self.gamma < 1 or not 0 < self.eps_anneal <= 1:
            raise ValueError("gamma must be in (0, 1) and eps_anneal in (0, 1]")
        if not 0 < self.rms_alpha < 1 or not self.rms_eps > 0:
            raise ValueError(f"rms_alpha must be in (0, 1) and rms_eps positive, got {self.rms_alpha!r}, {self.rms_eps!r}")

    @classmethod
    def from_dict(cls, values: dict) -> "DQNConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown DQN parameter(s): {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        return cls(**values)

    def learning_rate(self, episode: int) -> float:
        return self.lr * self.lr_decay**episode

    def epsilon(self, episode: int) -> float:
        frac = min(1.0, episode / (self.eps_anneal * self.episodes))
        return self.eps_start * (self.eps_end / self.eps_start) ** frac


def check_config(values) -> None:
    """``values`` (a mapping of DQNConfig fields, with or without ``arch``) checked: ValueError naming
    what is wrong."""
    if not isinstance(values, dict):
        raise ValueError(f"a DQN config must be a mapping, got {str(values)[:80]!r}")
    DQNConfig.from_dict({"arch": "base", **{k: v for k, v in values.items() if k != "arch"}})


class Replay:
    """A ring buffer of uint8 transitions."""

    def __init__(self, size: int):
        shape = (size, STATE_SIZE, STATE_SIZE, 3)
        self.obs = torch.zeros(shape, dtype=torch.uint8)
        self.next_obs = torch.zeros(shape, dtype=torch.uint8)
        self.actions = torch.zeros(size, dtype=torch.int64)
        self.rewards = torch.zeros(size, dtype=torch.float32)
        self.terminated = torch.zeros(size, dtype=torch.float32)
        self.pos, self.full, self.size = 0, False, size

    def __len__(self):
        return self.size if self.full else self.pos

    def add(self, obs, action, reward, next_obs, terminated):
        i = self.pos
        self.obs[i] = torch.from_numpy(obs)
        self.next_obs[i] = torch.from_numpy(next_obs)
        self.actions[i], self.rewards[i], self.terminated[i] = action, reward, float(terminated)
        self.pos = (i + 1) % self.size
        self.full = self.full or self.pos == 0

    def sample(self, rng: np.random.Generator, batch: int):
        idx = torch.from_numpy(rng.integers(0, len(self), batch))
        return self.obs[idx], self.actions[idx], self.rewards[idx], self.next_obs[idx], self.terminated[idx]

    KEYS = ("obs", "next_obs", "actions", "rewards", "terminated", "pos", "full")

    def state_dict(self):
        """The filled part only (a checkpoint early in training is small), copied out of the buffers."""
        n = len(self)
        filled = {k: getattr(self, k) if self.full else getattr(self, k)[:n].clone() for k in self.KEYS[:5]}
        return {**filled, "pos": self.pos, "full": self.full}

    def load_state_dict(self, state):
        """Load a ``state_dict`` (filled part or whole buffer) into this buffer's size, each field
        checked (ValueError naming the first that does not fit)."""
        if not isinstance(state, dict) or set(state) != set(self.KEYS):
            raise ValueError(f"the replay memory must hold {', '.join(self.KEYS)}")
        pos, full = state["pos"], state["full"]
        if type(full) is not bool or type(pos) is not int or not 0 <= pos < self.size:
            raise ValueError(f"the replay position {pos!r} is not within 0..{self.size - 1}")
        n = self.size if full else pos
        shapes = {"obs": (STATE_SIZE, STATE_SIZE, 3), "next_obs": (STATE_SIZE, STATE_SIZE, 3), "actions": (),
                  "rewards": (), "terminated": ()}
        for k, shape in shapes.items():
            v, buffer = state[k], getattr(self, k)
            if not isinstance(v, torch.Tensor) or v.dtype != buffer.dtype or tuple(v.shape[1:]) != shape \
                    or v.shape[0] not in (n, self.size):
                what = tuple(v.shape) if isinstance(v, torch.Tensor) else type(v).__name__
                raise ValueError(f"the replay memory's {k} is {what}, not {n} x {shape} of {buffer.dtype}")
            if k == "actions" and n and not bool(((v[:n] >= 0) & (v[:n] < N_ACTIONS)).all()):
                raise ValueError("the replay memory holds actions outside 0..6")
            if k in ("rewards", "terminated") and not bool(torch.isfinite(v[:n]).all()):
                raise ValueError(f"the replay memory's {k} are not all finite")
        for k in shapes:
            getattr(self, k)[:n] = state[k][:n]
        self.pos, self.full = pos, full


def resolve_device(device="cpu") -> torch.device:
    """``"auto"``: CUDA when ``torch.cuda.is_available()``, else the CPU; otherwise any device
    PyTorch names (``"cpu"``, ``"cuda"``, ``"cuda:1"``); CUDA without a GPU is refused."""
    if isinstance(device, str) and device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"unknown device {device!r}; valid: auto, cpu, cuda") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} requested, but this PyTorch ({torch.__version__}) sees no CUDA GPU")
    return dev


def to_cpu(obj):
    """``obj`` (tensors nested in dicts, lists and tuples) with every tensor on the CPU."""
    if isinstance(obj, torch.Tensor):
        return obj.cpu()
    if isinstance(obj, dict):
        return {k: to_cpu(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_cpu(v) for v in obj)
    return obj


class Agent:
    """A trained Q-network: ``agent(obs) -> action`` (greedy); also usable as ``agent(obs, info)``.
    ``device``: where the network runs (``resolve_device``); observations and Q-values stay NumPy."""

    def __init__(self, net: QNetwork, config: DQNConfig, metadata: dict | None = None, device="cpu"):
        self.device = resolve_device(device)
        self.net = net.to(self.device).eval()
        self.config = config
        self.metadata = metadata or {}

    @property
    def arch(self) -> str:
        return self.net.arch

    @torch.inference_mode()
    def q_values(self, obs: np.ndarray) -> np.ndarray:
        return self.net(torch.from_numpy(np.ascontiguousarray(obs))[None].to(self.device))[0].cpu().numpy()

    def act(self, obs: np.ndarray) -> int:
        return int(self.q_values(obs).argmax())

    def __call__(self, obs, info=None) -> int:
        return self.act(obs)


def image_digest(image: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(image).tobytes()).hexdigest()


class OutdatedCheckpoint(ValueError):
    """An agent file of an earlier checkpoint format: its weights do not fit today's network."""


_CHECKPOINT_KEYS = {"config": dict, "state_dict": dict, "metadata": dict, "task": dict, "progress": dict}


MAX_CHECKPOINT_BYTES = 320 << 20  # unpacked: a partial checkpoint with a full replay memory is 217 MB


def _check_size(path: Path) -> None:
    """Refuse, before loading, a checkpoint that is not a regular file or whose members unpack to
    over ``MAX_CHECKPOINT_BYTES`` (a compressed padding tensor would be inflated in memory)."""
    if not path.exists():
        raise ValueError(f"agent checkpoint not found: {path}")
    check_file(path, "agent checkpoint", MAX_CHECKPOINT_BYTES)
    try:
        with zipfile.ZipFile(path) as archive:
            unpacked = sum(info.file_size for info in archive.infolist())
    except (zipfile.BadZipFile, OSError, ValueError):
        return  # not a zip: torch.load says what it is
    if unpacked > MAX_CHECKPOINT_BYTES:
        raise ValueError(f"agent checkpoint {path} unpacks to {unpacked} bytes, over the {MAX_CHECKPOINT_BYTES} "
                         f"byte limit: refused, nothing in it was loaded")


def check_finite(state_dict: dict, path) -> None:
    """ValueError unless every floating tensor of ``state_dict`` is finite (no NaN or inf weights)."""
    bad = [k for k, v in state_dict.items()
           if isinstance(v, torch.Tensor) and v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:
        raise ValueError(f"{path} holds non-finite weights (NaN or inf) in {bad[0]}: refused")


def read_checkpoint(path) -> dict:
    """A checkpoint's contents, loaded with ``weights_only=True`` and checked for OHPL's keys;
    ValueError for anything else (never a suggestion to load it unsafely). Its size is checked
    before loading (``_check_size``)."""
    path = Path(path)
    _check_size(path)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for a bad file
        if isinstance(err, pickle.UnpicklingError) and str(err).startswith("Weights only load failed"):
            raise ValueError(f"cannot read agent checkpoint {path}: it holds Python objects an OHPL agent never "
                             f"contains: refused, nothing in it was run") from None
        first = (str(err).strip().splitlines() or [""])[0]
        raise ValueError(f"cannot read agent checkpoint {path}: {type(err).__name__}: {first}") from None
    if isinstance(ckpt, dict) and ckpt.get("format") == "ohpl-agent/1":
        raise OutdatedCheckpoint(f"{path} was trained by an older ohpl (format ohpl-agent/1, inputs not "
                                 f"zero-centred): train it again")
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ValueError(f"{path} is not an OHPL agent checkpoint (format {FORMAT})")
    for key, kind in _CHECKPOINT_KEYS.items():
        if not isinstance(ckpt.get(key), kind):
            raise ValueError(f"{path} is a damaged OHPL agent checkpoint: no valid {key!r}")
    return ckpt


def load_agent(path, device="cpu") -> Agent:
    """The agent in ``path`` (saved with CPU tensors), its network on ``device``."""
    ckpt = read_checkpoint(path)
    try:
        config = DQNConfig.from_dict({"start_box": LEGACY_START_BOX, **ckpt["config"]})
    except (TypeError, ValueError) as err:
        raise ValueError(f"{path} holds an invalid DQN config: {err}") from None
    net = QNetwork(config.arch)
    try:
        net.load_state_dict(ckpt["state_dict"])
    except (RuntimeError, TypeError, KeyError) as err:
        first = (str(err).strip().splitlines() or [""])[0]
        raise ValueError(f"{path}: its weights do not fit the {config.arch} network ({first})") from None
    check_finite(ckpt["state_dict"], path)
    return Agent(net, config, {**ckpt["metadata"], "task": ckpt["task"], "progress": ckpt["progress"]}, device)


def checkpoint_source(out) -> Path:
    """The file a resume reads: the agent file once it exists, else its partial checkpoint."""
    out = Path(out)
    return out if out.exists() else partial_path(out)


def _remove_partial(partial: Path) -> None:
    partial.unlink(missing_ok=True)
    history_csv_path(partial).unlink(missing_ok=True)


def _write_history(path: Path, rows: list[dict]):
    lines = [",".join(HISTORY_COLUMNS)]
    lines += [",".join(f"{r[c]:.6g}" if isinstance(r[c], float) else str(int(r[c])) for c in HISTORY_COLUMNS) for r in rows]
    write_text(path, "\n".join(lines) + "\n")


def localisation_task(image: np.ndarray, target_box, margin: int, augment=None) -> dict:
    """What a proxy agent learns, and the digest of the code that trains it: stored in its
    checkpoint, compared on resume. An augmented agent's task holds its augmentation's settings."""
    task = {"kind": "localisation", "image_sha256": image_digest(image), "image_shape": list(image.shape),
            "target_box": [int(v) for v in target_box], "margin": int(margin), "code": module_digest("ohpl.proxy.agent")}
    aug = augment_settings(augment)
    return task if aug is None else {**task, "augment": aug}


@dataclass(frozen=True)
class RunOptions:
    """How a DQN run goes, not what it learns (none is in its checkpoint's task or config).

    ``resume``: go on from ``out``'s checkpoint (refused on another task or config); ``progress``:
    a progress bar; ``extra_metadata``: more entries for the agent's metadata; ``device``: where the
    networks train (``resolve_device``); ``log_dir``: TensorBoard event files there (``TensorBoardLog``).
    """

    resume: bool = False
    progress: bool = True
    extra_metadata: dict | None = None
    device: str = "cpu"
    log_dir: str | Path | None = None


def train(image: np.ndarray, target_box, config: DQNConfig, out, *, margin: int = TRAIN_MARGIN, augment=None,
          **options) -> Agent:
    """Train a DQN on the proxy task over ``image``; checkpoints go to ``out`` (resumable).
    ``margin``: how far (px) the RoI may leave the image (``ohpl.proxy.env``); 0 is the paper's proxy.
    ``augment``: OHPL-aug's settings (``ohpl.proxy.augment.settings``: True for the defaults), None
    for plain training. ``options``: ``RunOptions``' fields (``resume``, ``progress``, ``device``...)."""
    env = LocalisationEnv(image, target_box, t_max=config.t_max, margin=margin, augment=augment,
                          start_box=config.start_box)
    task = localisation_task(env.image, env.target, env.margin, env.augment)
    return run_dqn(env, task, config, out, RunOptions(**options))


class TensorBoardLog:
    """Each episode's figures as TensorBoard scalars in ``log_dir`` (``torch.utils.tensorboard``),
    beside the history CSV: episode return, success, steps and final J; the mean loss, epsilon and
    learning rate. A resumed run drops what was logged after its checkpoint (``purge_step``)."""

    TAGS = {"return": "episode/return", "success": "episode/success", "steps": "episode/steps",
            "final_jaccard": "episode/final_jaccard", "loss": "train/loss", "eps": "train/epsilon",
            "lr": "train/learning_rate"}

    def __init__(self, log_dir, first_episode: int = 0):
        try:  # deferred: tensorboard is optional, and only a run with a log folder needs it
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise ValueError("--log-dir needs the tensorboard package (environment.txt pins it)") from None
        self.writer = SummaryWriter(str(log_dir), purge_step=first_episode or None, flush_secs=10)

    def episode(self, row: dict) -> None:
        for key, tag in self.TAGS.items():
            if np.isfinite(row[key]):
                self.writer.add_scalar(tag, row[key], row["episode"])

    def close(self) -> None:
        self.writer.close()


class _EpisodeLog:
    """Where each episode's row goes besides the history: the progress bar (or, in a job set, the
    set's status line) and TensorBoard."""

    def __init__(self, config: DQNConfig, options: RunOptions, name: str, first_episode: int):
        self.name, self.episodes = name, config.episodes
        self.board = TensorBoardLog(options.log_dir, first_episode) if options.log_dir is not None else None
        self.in_set = study_progress.in_set()  # a job set's bar shows the episodes instead of a bar of their own
        self.bar = tqdm(total=config.episodes, initial=first_episode, desc=f"train {config.arch}", unit="ep",
                        disable=not options.progress or self.in_set)

    def episode(self, history: list[dict]) -> None:
        if self.board is not None:
            self.board.episode(history[-1])
        episode = len(history)
        success = np.mean([h["success"] for h in history[-50:]])
        self.bar.set_postfix(success=f"{success:.2f}", eps=f"{history[-1]['eps']:.2f}")
        self.bar.update()
        if self.in_set:
            study_progress.running(f"{self.name} {episode}/{self.episodes} ep, success {success:.2f}",
                                   force=episode == self.episodes)

    def close(self) -> None:
        self.bar.close()
        if self.board is not None:
            self.board.close()


class _Learner:
    """What DQN learns with and what a resume restores: the Q-network and its target, the
    optimiser, the replay memory, the random generator, the history and the step count."""

    RESUME_KEYS = {"target", "optimiser", "replay", "rng", "env_rng", "torch_rng"}

    def __init__(self, config: DQNConfig, device: torch.device, augment: BatchAugment | None = None):
        torch.manual_seed(config.seed)
        self.config, self.device, self.augment = config, device, augment
        self.rng = np.random.default_rng(config.seed)
        self.q = QNetwork(config.arch).to(device)
        self.q_target = QNetwork(config.arch).to(device)
        self.q_target.load_state_dict(self.q.state_dict())
        self.optimiser = torch.optim.RMSprop(self.q.parameters(), lr=config.lr, alpha=config.rms_alpha,
                                             eps=config.rms_eps)
        self.replay = Replay(config.replay_size)
        self.history: list[dict] = []
        self.step = 0

    @property
    def episode(self) -> int:
        return len(self.history)

    def resume_state(self, env) -> dict:
        return {"target": to_cpu(self.q_target.state_dict()), "optimiser": to_cpu(self.optimiser.state_dict()),
                "replay": self.replay.state_dict(), "rng": self.rng.bit_generator.state,
                "env_rng": env.np_random.bit_generator.state, "torch_rng": torch.get_rng_state()}

    def load(self, ckpt: dict, env) -> None:
        """Load a partial checkpoint, field by field (each load raises on a field that does not fit)."""
        r, progress, history = ckpt.get("resume"), ckpt["progress"], ckpt.get("history")
        if not isinstance(r, dict) or set(r) != self.RESUME_KEYS:
            raise ValueError("its resume state lacks fields")
        episode, step, episodes = progress.get("episode"), progress.get("step"), self.config.episodes
        if type(episode) is not int or not 0 <= episode <= episodes or type(step) is not int or step < 0:
            raise ValueError(f"episode {episode!r} and step {step!r} must be counts, the episode at most {episodes}")
        if not isinstance(history, list) or len(history) != episode or not all(isinstance(h, dict) for h in history):
            raise ValueError(f"its history does not hold one row for each of its {episode} episodes")
        for net, state in ((self.q, ckpt["state_dict"]), (self.q_target, r["target"])):
            net.load_state_dict(state)
            check_finite(state, "the checkpoint")
        self.optimiser.load_state_dict(r["optimiser"])
        self.replay.load_state_dict(r["replay"])
        for generator, state in ((self.rng, r["rng"]), (env.np_random, r["env_rng"])):
            if not isinstance(state, dict) or state.get("bit_generator") != type(generator.bit_generator).__name__:
                raise ValueError("a random generator's state is not a PCG64 state")
            generator.bit_generator.state = state
        if not isinstance(r["torch_rng"], torch.Tensor) or r["torch_rng"].shape != torch.get_rng_state().shape:
            raise ValueError("PyTorch's random state has the wrong size")
        torch.set_rng_state(r["torch_rng"])
        self.history, self.step = list(history), step

    def act(self, obs: np.ndarray, eps: float, random_steps: int) -> int:
        """Uniformly random for the first ``random_steps`` steps and with probability ``eps``, else greedy."""
        if self.step < random_steps or self.rng.random() < eps:
            return int(self.rng.integers(N_ACTIONS))
        with torch.no_grad():
            return int(self.q(torch.from_numpy(obs)[None].to(self.device)).argmax())

    def learn(self, obs, action, reward, next_obs, terminated) -> float | None:
        """Store a transition, then (once the memory holds enough) one update on a sampled batch and,
        every ``target_update`` steps, the target network's sync; the update's loss or None."""
        config = self.config
        self.replay.add(obs, action, reward, next_obs, terminated)
        self.step += 1
        loss = None
        if len(self.replay) >= max(config.learning_starts, config.batch_size):
            batch = [x.to(self.device) for x in self.replay.sample(self.rng, config.batch_size)]
            loss = _update(self.q, self.q_target, self.optimiser, batch, config, self.augment)
        if self.step % config.target_update == 0:
            self.q_target.load_state_dict(self.q.state_dict())
        return loss


class _Checkpoints:
    """A run's files: the finished agent ``out``, its partial checkpoint until then, and their histories."""

    def __init__(self, out, task: dict, config: DQNConfig):
        self.out, self.task, self.config = Path(out), task, config
        self.partial = partial_path(self.out)

    def resume(self, learner: _Learner, env, resume: bool) -> Path | None:
        """Load the checkpoint into ``learner`` when ``resume``; the checkpoint's path if it holds a
        complete agent. Without ``resume`` an existing checkpoint is refused, not overwritten."""
        source = checkpoint_source(self.out)
        if not source.exists():
            return None
        if not resume:
            raise ValueError(f"{source} exists: pass resume=True (--resume) to go on, or choose another path")
        ckpt = read_checkpoint(source)
        if ckpt["task"] != self.task or ckpt["config"] != asdict(self.config):
            raise ValueError(f"cannot resume {source}: it was trained on another task or config")
        if ckpt["progress"].get("complete") is True:
            _remove_partial(self.partial)
            return source
        try:
            learner.load(ckpt, env)
        except (ValueError, TypeError, KeyError, RuntimeError, IndexError) as err:
            first = (str(err).strip().splitlines() or [type(err).__name__])[0][:200]
            raise ValueError(f"cannot resume {source}: a damaged checkpoint ({first}); delete it to train "
                             f"afresh") from None
        return None

    def save(self, learner: _Learner, env, metadata: dict, complete: bool) -> None:
        """Write the agent (``complete``, then the partial files go) or a partial checkpoint, atomically."""
        ckpt = {"format": FORMAT, "config": asdict(self.config), "state_dict": to_cpu(learner.q.state_dict()),
                "metadata": metadata, "task": self.task, "history": learner.history,
                "progress": {"episode": learner.episode, "step": learner.step, "complete": complete}}
        if not complete:
            ckpt["resume"] = learner.resume_state(env)
        path = self.out if complete else self.partial
        atomic_write(path, lambda tmp: torch.save(ckpt, tmp))
        _write_history(history_csv_path(path), learner.history)
        if complete:
            _remove_partial(self.partial)


@contextmanager
def flushing_denormals():
    """Treat subnormal floats as zero in this thread (PyTorch's default, off, is restored after).

    RMSprop's squared-gradient averages of rarely active weights decay into subnormals, and
    arithmetic on those is many times slower: flushing them made a Scratch step 9-13 % faster.
    The parameters came out bit-identical: the root of a subnormal average is far below ``rms_eps``.
    """
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


@flushing_denormals()
def run_dqn(env, task: dict, config: DQNConfig, out, options: RunOptions = RunOptions(), random_steps: int = 0,
            reset_options=None) -> Agent:
    """The DQN loop over any env with 84x84x3 uint8 observations and 7 actions.

    ``task`` identifies what is learnt: a resume on another task or config is refused.
    ``random_steps``: uniformly random actions for the first steps (Scratch's exploration phase);
    ``reset_options(rng) -> dict``: options for each episode's reset (e.g. a random start).
    The replay memory stays in CPU memory whatever ``options.device``, and checkpoints hold CPU
    tensors (they load anywhere). The CPU's numbers are the reference.
    """
    device = resolve_device(options.device)
    augment = None
    if config.batch_augment is not None:
        if not hasattr(env, "target"):
            raise ValueError("batch_augment needs the proxy env (one image and its target box)")
        augment = BatchAugment(config.batch_augment, env.image, env.target, config.seed)
    learner = _Learner(config, device, augment)
    env.reset(seed=config.seed)
    files = _Checkpoints(out, task, config)
    complete = files.resume(learner, env, options.resume)
    if complete:
        return load_agent(complete, device)
    q = learner.q
    metadata = {**provenance(asdict(config), getattr(env, "renderer", None)), "device": device.type,
                **(options.extra_metadata or {}), "filter_impl": q.filter.impl if q.filter is not None else None}
    log = _EpisodeLog(config, options, files.out.stem, learner.episode)
    start = time.perf_counter() - (learner.history[-1]["wall_s"] if learner.history else 0.0)
    while learner.episode < config.episodes:
        eps, lr = config.epsilon(learner.episode), config.learning_rate(learner.episode)
        for group in learner.optimiser.param_groups:
            group["lr"] = lr
        obs, info = env.reset(options=reset_options(learner.rng) if reset_options else None)
        ret, losses, t, done, terminated = 0.0, [], 0, False, False
        while not done:
            action = learner.act(obs, eps, random_steps)
            next_obs, r, terminated, truncated, info = env.step(action)
            loss = learner.learn(obs, action, r, next_obs, terminated)
            if loss is not None:
                losses.append(loss)
            obs, ret, done, t = next_obs, ret + r, terminated or truncated, t + 1
        learner.history.append({"episode": learner.episode, "return": ret, "steps": t, "success": int(terminated),
                                "final_jaccard": float(info.get("jaccard", float("nan"))), "eps": eps, "lr": lr,
                                "loss": float(np.mean(losses)) if losses else float("nan"),
                                "wall_s": time.perf_counter() - start})
        log.episode(learner.history)
        if learner.episode % config.checkpoint_every == 0 and learner.episode < config.episodes:
            files.save(learner, env, metadata, complete=False)
    log.close()
    files.save(learner, env, metadata, complete=True)
    return Agent(q, config, {**metadata, "task": task}, device)


def _update(q, q_target, optimiser, batch, config: DQNConfig, augment: BatchAugment | None = None) -> float:
    """One DQN update; with ``augment``, on its views of the batch (each target used ``uses`` times)."""
    obs, actions, rewards, next_obs, terminated = batch
    uses = 1
    if augment is not None:
        obs, next_obs, uses = augment.views(obs, next_obs)
    with torch.no_grad():
        target = rewards + config.gamma * (1.0 - terminated) * q_target(next_obs).max(1).values
    pred = q(obs).gather(1, actions.repeat(uses)[:, None])[:, 0]
    target = target.repeat(uses)
    loss = F.smooth_l1_loss(pred, target)
    optimiser.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(q.parameters(), config.grad_clip)
    optimiser.step()
    return loss.detach().item()
