"""``ohpl export``: an agent's Q-network as ONNX, for robot stacks that load it (onnxruntime, TensorRT).

The graph takes what the agent takes, ``state``: uint8 (N, 84, 84, 3), the camera image through
``ohpl.proxy.images.to_state``; and gives ``q_values``: float32 (N, 7) in the order of ``ohpl.ACTIONS``
(the greedy action is their argmax). Arch ``full`` exports the dynamic filter through its PyTorch
reference path (``filter_impl="reference"``, the same weights), so the file needs no custom op.
Needs the ``onnx`` extra (``pip install -e '.[onnx]'``); ``parity`` compares onnxruntime with PyTorch.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import logging
import warnings
from pathlib import Path

import numpy as np
import torch

from ohpl import ACTIONS, STATE_SIZE
from ohpl.provenance.manifest import atomic_write
from ohpl.proxy.agent import load_agent
from ohpl.proxy.agent_files import agent_sha256
from ohpl.proxy.network import QNetwork

OPSET = 18
EXTRA = "pip install -e '.[onnx]'"


def _require(module: str):
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ValueError(f"ohpl export needs {module}: {EXTRA}") from None


def reference_network(agent):
    """``agent``'s network with the filter's PyTorch reference path, in eval mode, on the CPU."""
    net = QNetwork(agent.config.arch, filter_impl="reference" if agent.config.arch == "full" else None)
    net.load_state_dict({k: v.cpu() for k, v in agent.net.state_dict().items()})
    return net.eval()


@contextlib.contextmanager
def _quiet_exporter():
    """The exporter's notes (optional torchvision ops, deprecations) kept off stderr."""
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        logger.setLevel(level)


def export_onnx(agent_path, onnx_path) -> dict:
    """Write ``agent_path``'s Q-network to ``onnx_path`` (atomically); returns what it wrote."""
    _require("onnx"), _require("onnxscript")
    onnx_path = Path(onnx_path)
    if onnx_path.suffix != ".onnx":
        raise ValueError(f"--onnx must name a .onnx file, got {onnx_path}")
    agent = load_agent(agent_path)
    net = reference_network(agent)
    states = torch.zeros(2, STATE_SIZE, STATE_SIZE, 3, dtype=torch.uint8)
    batch = torch.export.Dim("batch")

    def write(tmp):
        with contextlib.redirect_stdout(io.StringIO()), _quiet_exporter():  # it reports its passes
            program = torch.onnx.export(net, (states,), input_names=["state"], output_names=["q_values"],
                                        dynamic_shapes={"states": {0: batch}}, opset_version=OPSET, dynamo=True,
                                        external_data=False)
        meta = {"ohpl_arch": agent.config.arch, "ohpl_agent_sha256": agent_sha256(agent_path),
                "ohpl_actions": ",".join(robot for _, robot in ACTIONS)}
        for key, value in meta.items():
            program.model.metadata_props[key] = value
        program.save(tmp, external_data=False)

    atomic_write(onnx_path, write)
    return {"onnx": str(onnx_path), "arch": agent.config.arch, "opset": OPSET, "input": "state uint8 (N, 84, 84, 3)",
            "output": "q_values float32 (N, 7)"}


def parity(agent_path, onnx_path, n: int = 100, seed: int = 0) -> float:
    """The largest absolute difference between onnxruntime's and PyTorch's Q-values (the agent as
    loaded, its default filter implementation) on ``n`` random states."""
    ort = _require("onnxruntime")
    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    states = np.random.default_rng(seed).integers(0, 256, (n, STATE_SIZE, STATE_SIZE, 3), dtype=np.uint8)
    q_onnx = session.run(["q_values"], {"state": states})[0]
    agent = load_agent(agent_path)
    with torch.no_grad():
        q_torch = agent.net(torch.from_numpy(states).to(agent.device)).cpu().numpy()
    return float(np.abs(q_onnx - q_torch).max())
