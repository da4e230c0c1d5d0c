import os
from pathlib import Path

import numpy as np
import pytest

SHARED = Path(__file__).resolve().parents[2] / "shared"


def synthetic_scene(seed: int = 0) -> np.ndarray:
    """A 360x360 test image made in code: a textured disc on a checkered, noisy background."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:360, :360]
    image = np.where(((xx // 30 + yy // 30) % 2)[..., None] == 0, 200, 140).astype(np.float32) * np.ones(3)
    image += rng.normal(0, 8, image.shape)
    disc = (xx - 190) ** 2 + (yy - 170) ** 2 < 28**2
    stripes = (np.sin(xx / 3.0) > 0)[..., None] * np.array([60, 0, 0])
    image[disc] = (np.array([200, 40, 40]) + stripes)[disc]
    return np.clip(image, 0, 255).astype(np.uint8)


TARGET = (150, 130, 80)


@pytest.fixture(autouse=True)
def no_ray_cluster_outlives_its_test():
    """A test that ran jobs on Ray leaves no connection or cluster for the next one, whose
    ``workers=1`` jobs would otherwise run on it."""
    yield
    from ohpl.study import jobs

    if jobs._LOCAL is not None or os.environ.get(jobs.ADDRESS_ENV):
        jobs.shutdown()


@pytest.fixture(scope="session")
def scene():
    return synthetic_scene()


@pytest.fixture
def ycb_dir():
    path = os.environ.get("OHPL_YCB_DIR")
    if not path:
        pytest.skip("OHPL_YCB_DIR is unset: YCB-based cases need the YCB objects (see `ohpl fetch-ycb`)")
    return Path(path)


def stand_in_trainer(role, pid_file):
    """A Scratch trainer for worker tests: "sleep" records its pid and sleeps for 5 minutes;
    "fail" raises once the sleeper has started."""
    import os
    import time
    from pathlib import Path

    if role == "sleep":
        Path(pid_file).write_text(str(os.getpid()))
        time.sleep(300)
    while not Path(pid_file).exists():
        time.sleep(0.05)
    raise ValueError("this trainer fails")
