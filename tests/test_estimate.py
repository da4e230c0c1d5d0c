"""Before a long job set: how many agents are to train and about how long, from the paper run's costs."""

from dataclasses import replace

from ohpl.study import estimate
from ohpl.proxy.agent import DQNConfig


def jobs(n, arch, episodes):
    return [{"config": replace(DQNConfig(), arch=arch, episodes=episodes), "out": f"a{k}.pt"} for k in range(n)]


def test_a_long_set_is_announced_with_its_count_and_time():
    base, full = estimate.episode_s("train", "base"), estimate.episode_s("train", "full")
    assert 0 < base < full  # measured in results/paper's histories
    said = []
    todo = jobs(8, "base", 500) + jobs(8, "full", 500)
    done = {"a0.pt"}
    text = estimate.announce("OHPL agents", "train", todo, lambda j: j["out"] not in done, 2, said.append)
    expected = 7 * (base + full) * 500 / 2  # a0.pt of each arch is done
    assert said == [text] and "OHPL agents: 14 of 16 to train" in text and "2 worker(s)" in text
    assert estimate.duration(expected) in text and f"base {base:.2f} s" in text


def test_short_or_unknown_sets_say_nothing():
    assert estimate.announce("x", "train", jobs(1, "base", 5), lambda j: True, 1, print) is None
    assert estimate.announce("x", "train", [{"out": "a"}], lambda j: True, 1, print) is None
    assert estimate.duration(59) == "1 min" and estimate.duration(3725) == "1 h 02 min"
