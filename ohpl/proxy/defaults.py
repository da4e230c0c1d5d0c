"""The proxy training's defaults, shared by ``DQNConfig``, the command line and the study's
notebooks, and importable without PyTorch."""

EPISODES = 500  # training episodes of an OHPL agent
CHECKPOINT_EVERY = 50  # episodes between checkpoints
START_BOXES = ("far", "any")  # the proxy's start-box distributions (ohpl.proxy.starts)
DEFAULT_START_BOX = "far"
