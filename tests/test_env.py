import numpy as np
import pytest
from conftest import TARGET
from gymnasium.utils.env_checker import check_env

from ohpl.proxy.boxes import random_box_containing, transition
from ohpl.proxy.env import LocalisationEnv, reward
from ohpl.proxy.images import check_box, jaccard, to_state

SHAPE = (360, 360, 3)


@pytest.mark.parametrize("action,expected", [
    (0, (90, 100, 100)), (1, (110, 100, 100)), (2, (100, 90, 100)), (3, (100, 110, 100)),
    (4, (110, 110, 80)), (5, (113, 113, 75)), (6, (100, 100, 100)),
])
def test_each_action_moves_the_box(action, expected):
    box = (100, 100, 100) if action != 5 else (125, 125, 50)
    if action == 5:  # zoom out of w=50 with sigma 0.1: d = round(5 / 0.8) = 6
        expected = (119, 119, 62)
    assert transition(box, action, 0.1, SHAPE) == expected


@pytest.mark.parametrize("sigma", [0.05, 0.1, 0.15])
@pytest.mark.parametrize("w", [40, 99, 200])
def test_zoom_is_centred_and_zoom_out_inverts_zoom_in(sigma, w):
    box = (80, 90, w)
    x, y, nw = transition(box, 4, sigma, SHAPE)
    assert (x + nw / 2, y + nw / 2) == (80 + w / 2, 90 + w / 2)
    assert abs(nw - w * (1 - 2 * sigma)) <= 1
    assert transition((x, y, nw), 5, sigma, SHAPE) == box


@pytest.mark.parametrize("box,action", [
    ((0, 100, 50), 0), ((310, 100, 50), 1), ((100, 0, 50), 2), ((100, 310, 50), 3),  # each edge
    ((0, 0, 360), 5), ((150, 150, 20), 4), ((150, 150, 21), 4),  # w = 360 out, w = 20 in
    ((3, 100, 50), 5),  # zoom out through the left edge
])
def test_refused_moves_keep_the_box(box, action):
    assert transition(box, action, 0.1, SHAPE) == box


def test_zoom_out_limited_to_360():
    big = (400, 400, 3)  # the box fits the image but would be wider than 360
    assert transition((20, 20, 350), 5, 0.05, big) == (20, 20, 350)
    assert transition((20, 20, 330), 5, 0.01, big) == (17, 17, 336)


def test_margin_lets_the_roi_leave_the_image_by_that_much():
    m = 60
    assert transition((0, 100, 50), 0, 0.1, SHAPE, margin=m) == (-5, 100, 50)
    assert transition((-60, 100, 50), 0, 0.1, SHAPE, margin=m) == (-60, 100, 50)  # at the grown edge
    assert transition((370, 370, 50), 3, 0.1, SHAPE, margin=m) == (370, 370, 50)  # 425 > 360 + 60
    assert transition((0, 0, 360), 5, 0.1, SHAPE, max_w=360 + 2 * m, margin=m) == (-45, -45, 450)
    rng = np.random.default_rng(0)
    boxes = [random_box_containing(TARGET, SHAPE, rng, margin=m) for _ in range(500)]
    for x, y, w in boxes:
        check_box((x, y, w), SHAPE, margin=m)
        assert x <= TARGET[0] and y <= TARGET[1] and x + w >= TARGET[0] + TARGET[2] and y + w >= TARGET[1] + TARGET[2]
    assert any(x < 0 or y < 0 or max(x, y) + w > 360 for x, y, w in boxes)  # some starts see beyond I


def test_margin_states_mirror_the_image_beyond_its_edges(scene):
    plain, grown = LocalisationEnv(scene, TARGET, margin=0), LocalisationEnv(scene, TARGET, margin=40)
    inside = (30, 40, 200)
    assert np.array_equal(plain.reset(options={"box": inside})[0], grown.reset(options={"box": inside})[0])
    state, info = grown.reset(options={"box": (-40, -40, 440)})
    mirrored = np.concatenate([scene[40:0:-1], scene, scene[-2:-42:-1]], axis=0)
    mirrored = np.concatenate([mirrored[:, 40:0:-1], mirrored, mirrored[:, -2:-42:-1]], axis=1)
    assert np.array_equal(state, to_state(mirrored, (0, 0, 440)))
    assert grown.max_w == 440 and info["box"] == (-40, -40, 440)
    with pytest.raises(ValueError, match="at least -40"):
        grown.reset(options={"box": (-41, 0, 100)})
    with pytest.raises(ValueError, match="leaves the 360x360 image grown by 40 px"):
        grown.reset(options={"box": (0, 0, 401)})
    for bad in (-1, 1.5, 360, True):
        with pytest.raises(ValueError, match="margin must be"):
            LocalisationEnv(scene, TARGET, margin=bad)


def test_reward_branches():
    assert reward(0.81) == 1.0
    assert reward(0.8) == pytest.approx(-0.1)
    assert reward(0.5) == pytest.approx(-0.25)
    assert reward(0.0) == -1.0


def test_jaccard():
    assert jaccard((0, 0, 10), (0, 0, 10)) == 1.0
    assert jaccard((0, 0, 10), (10, 0, 10)) == 0.0
    assert jaccard((0, 0, 10), (5, 0, 10)) == pytest.approx(50 / 150)


def test_initial_boxes_contain_target():
    rng = np.random.default_rng(0)
    for _ in range(500):
        x, y, w = random_box_containing(TARGET, SHAPE, rng)
        check_box((x, y, w))
        assert x <= TARGET[0] and y <= TARGET[1] and x + w >= TARGET[0] + TARGET[2] and y + w >= TARGET[1] + TARGET[2]
        assert jaccard((x, y, w), TARGET) <= 0.8  # never a success already
    assert random_box_containing((0, 0, 350), SHAPE, rng)[2] >= 350  # no unsolved start fits: any containing box


def test_check_env(scene):
    check_env(LocalisationEnv(scene, TARGET), skip_render_check=False)


def test_state_is_the_resized_crop(scene):
    env = LocalisationEnv(scene, TARGET)
    obs, info = env.reset(seed=1, options={"box": (10, 20, 200)})
    assert obs.shape == (84, 84, 3) and obs.dtype == np.uint8
    assert np.array_equal(obs, to_state(scene, (10, 20, 200)))
    assert info["box"] == (10, 20, 200) and info["jaccard"] == jaccard((10, 20, 200), TARGET)


def test_fast_resize_path_gives_cv2_bytes(scene):
    import cv2

    f32 = scene.astype(np.float32)
    for w in range(20, 361):
        plain = cv2.resize(scene[0:w, 0:w], (84, 84), interpolation=cv2.INTER_AREA)
        assert np.array_equal(to_state(scene, (0, 0, w), f32), plain), w


def test_terminated_on_success_truncated_at_t_max(scene):
    env = LocalisationEnv(scene, TARGET, t_max=50)
    env.reset(seed=0, options={"box": (TARGET[0] - 4, TARGET[1], TARGET[2])})
    _, r, terminated, truncated, info = env.step(1)  # shift right onto the target
    assert terminated and not truncated and r == 1.0 and info["jaccard"] > 0.8
    env.reset(seed=0, options={"box": (0, 0, 360)})
    for t in range(50):
        _, _, terminated, truncated, _ = env.step(6)  # no-op: never succeeds
        assert not terminated and truncated == (t == 49)


def test_same_seed_same_episode(scene):
    def run(seed):
        env = LocalisationEnv(scene, TARGET)
        out = [env.reset(seed=seed)[1]["box"]]
        out += [env.step(a % 7)[4]["box"] for a in range(30)]
        return out

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_render_draws_boxes(scene):
    env = LocalisationEnv(scene, TARGET)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == scene.shape and not np.array_equal(frame, scene)


@pytest.mark.parametrize("box,msg", [
    ((300, 300, 100), "leaves"), ((10, 10, 19), "at least 20"), ((1.5, 2, 30), "integer"),
    ((-1, 2, 30), "non-negative"), ((1, 2), "3 values"),
])
def test_bad_boxes(scene, box, msg):
    with pytest.raises(ValueError, match=msg):
        LocalisationEnv(scene, box)


@pytest.mark.parametrize("image,msg", [
    (np.zeros((360, 360), np.uint8), "HxWx3"), (np.zeros((360, 360, 4), np.uint8), "HxWx3"),
    (np.zeros((360, 360, 3), np.float32), "uint8"),
])
def test_bad_images(image, msg):
    with pytest.raises(ValueError, match=msg):
        LocalisationEnv(image, TARGET)


def test_every_state_is_the_crop_of_its_box_also_after_no_ops_and_refused_moves(scene):
    """States are reused when the box did not change: each is still the resized crop of its own
    box, and a caller's writes into a returned state do not reach the next one."""
    env = LocalisationEnv(scene, TARGET)
    env.reset(seed=3, options={"box": (0, 0, 360)})
    rng = np.random.default_rng(3)
    grown = env._grown
    for action in [6, 6, 5, 5, *rng.integers(0, 7, 60)]:
        state, *_, info = env.step(int(action))
        x, y, w = info["box"]
        m = env.margin
        assert np.array_equal(state, to_state(grown, (x + m, y + m, w))), info["box"]
        state[:] = 0


@pytest.mark.parametrize("action", [7, -1, 1.0, True, "1", np.float32(2), np.array([1])])
def test_step_refuses_what_is_not_an_action(scene, action):
    env = LocalisationEnv(scene, TARGET)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an integer in \[0, 7\)"):
        env.step(action)
    assert env.step(np.int64(6))[4]["t"] == 1 and env.step(np.array(6))[4]["t"] == 2
