"""Stage capture (notebook 01): each object's hand-eye image I, its target box, and the test views."""

from __future__ import annotations

import json
from pathlib import Path

from ohpl.provenance.layout import object_label
from ohpl.proxy.images import check_box, load_image
from ohpl.study.stage import Stage, require

STAGE = Stage("capture", "01_capture")


def load_capture(run_dir, obj) -> dict:
    """The capture of ``obj``: ``I``, its box, the test images and their boxes, the renderer."""
    d = require(Path(run_dir) / "capture" / object_label(obj), "capture")
    image = load_image(require(d / "image.png", "capture"))
    target = json.loads((d / "target.json").read_text())
    box = check_box([target[k] for k in "xyw"], image.shape)
    test_boxes = json.loads(require(d / "test" / "boxes.json", "capture").read_text())
    return {"dir": d, "image": image, "box": box,
            "test": {name: (d / "test" / f"{name}.png", tuple(b[k] for k in "xyw")) for name, b in test_boxes.items()},
            "renderer": json.loads((d / "manifest.json").read_text()).get("renderer"), "object": target.get("object")}
