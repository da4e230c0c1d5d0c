"""The proxy training's defaults, shared by ``DQNConfig``, the command line and the study's
notebooks, and importable without PyTorch."""

EPISODES = 500  # training episodes of an OHPL agent
CHECKPOINT_EVERY = 50  # episodes between checkpoints
START_BOXES = ("far", "any")  # the proxy's start-box distributions (ohpl.proxy.starts)
DEFAULT_START_BOX = "far"
# OHPL archs beyond the paper's base and full: the full network trained with an augmentation,
# OHPL-aug's own (ohpl.proxy.augment) or one of the field's batch augmentations (ohpl.proxy.batch_augment)
AUG_ARCH = "aug"
OHPL_AUGMENT = "ohpl"  # OHPL-aug's painted episodes
BATCH_AUGMENTS = ("drq", "svea")  # the field's, on every sampled batch
AUGMENTED_ARCHS = {AUG_ARCH: OHPL_AUGMENT, **{name: name for name in BATCH_AUGMENTS}}  # arch -> its augmentation
AUGMENTS = (OHPL_AUGMENT, *BATCH_AUGMENTS)
