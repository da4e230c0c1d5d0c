"""``ohpl train --log-dir DIR``: TensorBoard event files beside the history CSV."""

import pandas as pd
import pytest
from conftest import TARGET
from test_cli import ohpl

from ohpl.proxy.images import save_image

pytest.importorskip("tensorboard")


@pytest.mark.slow
def test_train_writes_tensorboard_scalars_for_every_episode(tmp_path, scene):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    save_image(tmp_path / "scene.png", scene)
    res = ohpl("train", "--image", tmp_path / "scene.png", "--box", ",".join(map(str, TARGET)), "--arch", "base",
               "--episodes", "3", "--out", tmp_path / "a.pt", "--log-dir", tmp_path / "tb")
    assert res.returncode == 0, res.stderr
    events = EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"episode/return", "episode/success", "train/epsilon", "train/learning_rate"} <= tags
    history = pd.read_csv(tmp_path / "a.history.csv")
    returns = [e.value for e in events.Scalars("episode/return")]
    assert [e.step for e in events.Scalars("episode/return")] == [0, 1, 2]
    assert returns == pytest.approx(list(history["return"]), abs=1e-3)  # the CSV keeps fewer digits
