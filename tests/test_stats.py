"""ohpl.analysis.stats against hand-computed cases."""

import math

import numpy as np
import pandas as pd
import pytest

from ohpl.analysis import stats

B = 2000  # resamples: enough for the checks below, quick


def runs_of(agents: dict, **const) -> pd.DataFrame:
    """``{(object, seed): [0/1 outcomes]}`` -> a runs frame, ``const`` columns added."""
    rows = [{"object": o, "seed": s, "trial": i, "success": v, **const}
            for (o, s), outcomes in agents.items() for i, v in enumerate(outcomes)]
    return pd.DataFrame(rows)


# -- IQM --------------------------------------------------------------------------------------------------

def test_iqm_multiple_of_four_is_the_mean_of_the_middle_half():
    assert stats.interquartile_mean([4, 1, 3, 2]) == pytest.approx(2.5)
    assert stats.interquartile_mean([0, 0, 1, 2, 3, 4, 100, 100]) == pytest.approx(2.5)


def test_iqm_fractional_weights_by_hand():
    # n = 3: weights 1/6, 2/3, 1/6; n = 5: 0, .3, .4, .3, 0; n = 2: the mean; n = 1: the score
    assert stats.interquartile_mean([10, 0, 1]) == pytest.approx((0 + 4 * 1 + 10) / 6)
    assert stats.interquartile_mean([1, 2, 3, 4, 100]) == pytest.approx(0.3 * 2 + 0.4 * 3 + 0.3 * 4)
    assert stats.interquartile_mean([0.2, 0.6]) == pytest.approx(0.4)
    assert stats.interquartile_mean([0.7]) == pytest.approx(0.7)


@pytest.mark.parametrize("n", range(1, 14))
def test_iqm_weights_sum_to_one_and_drop_the_outer_quarters(n):
    w = stats.iqm_weights(n)
    outer = n // 4  # scores wholly below the 25th or above the 75th percentile
    assert w.sum() == pytest.approx(1.0) and (w >= 0).all()
    assert w[:outer].sum() == 0 and w[n - outer:].sum() == 0
    if n % 4 == 0:
        assert np.allclose(w[outer:n - outer], 2 / n)


def test_iqm_of_nothing_is_refused():
    with pytest.raises(ValueError, match="at least one score"):
        stats.interquartile_mean([])


# -- cells ------------------------------------------------------------------------------------------------

def test_cell_mean_is_over_agents_and_the_binomial_se_over_pooled_runs():
    runs = runs_of({("a", 0): [1, 1, 0], ("b", 0): [1]}, method="ohpl", arch="full")
    cell = stats.cell_stats(runs, ["method", "arch"], resamples=B).iloc[0]
    assert cell["mean"] == pytest.approx((2 / 3 + 1) / 2)  # not the pooled 3/4
    assert cell["iqm"] == pytest.approx((2 / 3 + 1) / 2)
    assert cell["pooled"] == pytest.approx(0.75)
    assert cell["binomial_se"] == pytest.approx(math.sqrt(0.75 * 0.25 / 4))
    assert (cell["agents"], cell["runs"], cell["seeds"]) == (2, 4, 1)
    assert "one seed" in cell["flag"]


@pytest.mark.parametrize("value", [0, 1])
def test_all_agents_equal_and_certain_gives_a_degenerate_interval(value):
    runs = runs_of({(o, s): [value] * 3 for o in "abc" for s in (0, 1)})
    cell = stats.cell_stats(runs, [], resamples=B).iloc[0]
    assert cell["low"] == cell["high"] == cell["mean"] == value
    assert cell["iqm_low"] == cell["iqm_high"] == value
    assert cell["flag"] == ""


def test_one_agent_is_flagged_and_its_interval_is_over_runs():
    cell = stats.cell_stats(runs_of({("a", 0): [1, 0] * 10}), [], resamples=B).iloc[0]
    assert cell["agents"] == 1 and "one agent" in cell["flag"]
    assert cell["low"] < 0.5 < cell["high"]


def test_interval_contains_the_mean_and_shrinks_with_more_agents():
    def width(k):
        agents = {(f"o{i}", 0): [i % 2] * 4 for i in range(k)}
        cell = stats.cell_stats(runs_of(agents), [], resamples=B).iloc[0]
        assert cell["low"] <= cell["mean"] == 0.5 <= cell["high"]
        return cell["high"] - cell["low"]

    assert width(40) < width(10) < width(4)


def test_the_run_level_adds_its_variance_to_the_agent_level():
    # resample A agents, then each one's n runs: Var(mean*) = (var(p) + mean(p (1 - p) / n)) / A
    k, n = np.array([1, 2, 3, 3]), np.array([4, 4, 4, 4])
    p = k / n
    expected = (p.var() + np.mean(p * (1 - p) / n)) / p.size
    rng = np.random.default_rng(0)
    idx = rng.integers(p.size, size=(20000, p.size))
    boot = stats._resample(k, n, idx, rng).mean(axis=1)
    assert boot.var() == pytest.approx(expected, rel=0.05)
    assert boot.var() > 1.5 * p.var() / p.size  # the agent level alone would give this


def test_cells_are_reproducible_and_independent_of_the_other_cells():
    runs = pd.concat([runs_of({(o, s): [1, 0, s % 2] for o in "ab" for s in (0, 1, 2)}, start=st)
                      for st in ("M", "B")])
    both = stats.cell_stats(runs, ["start"], resamples=B)
    alone = stats.cell_stats(runs[runs["start"] == "B"], ["start"], resamples=B)
    pd.testing.assert_series_equal(both.iloc[1], alone.iloc[0], check_names=False)
    assert not both.equals(stats.cell_stats(runs, ["start"], resamples=B, seed=1))


@pytest.mark.parametrize("bad, message", [
    (pd.DataFrame({"success": [1, 2], "object": ["a", "a"]}), "0 or 1"),
    (pd.DataFrame({"object": ["a"]}), "lacks column"),
    (pd.DataFrame({"success": []}), "empty"),
])
def test_bad_runs_are_refused(bad, message):
    with pytest.raises(ValueError, match=message):
        stats.cell_stats(bad, ["object"])


# -- paired contrasts --------------------------------------------------------------------------------

def arch_runs(full: dict, base: dict, method="ohpl") -> pd.DataFrame:
    return pd.concat([runs_of(full, arch="full", method=method), runs_of(base, arch="base", method=method)])


def test_paired_difference_by_hand():
    runs = arch_runs({("a", 0): [1, 1], ("b", 0): [1, 0]}, {("a", 0): [0, 1], ("b", 0): [1, 0]})
    d = stats.paired_difference(runs, "arch", "full", "base", resamples=B).iloc[0]
    assert d["mean"] == pytest.approx((0.5 + 0.0) / 2)
    assert (d["pairs"], d["unpaired"]) == (2, 0)
    assert d["low"] <= d["mean"] <= d["high"]


def test_pairs_that_differ_by_the_same_certain_amount_give_an_exact_interval():
    full = {(o, s): [1, 1, 1] for o in "abcd" for s in (0, 1)}
    base = {(o, s): [0, 0, 0] for o in "abcd" for s in (0, 1)}
    d = stats.paired_difference(arch_runs(full, base), "arch", "full", "base", resamples=B).iloc[0]
    assert d["mean"] == d["low"] == d["high"] == 1.0


def test_only_seeds_both_sides_have_are_paired():
    ohpl = runs_of({(o, s): [1] * 2 for o in "ab" for s in (0, 1, 2)}, method="ohpl", arch="full")
    scratch = runs_of({(o, 0): [0] * 2 for o in "ab"}, method="scratch", arch="full")
    paired, unpaired = stats.pair_scores(pd.concat([ohpl, scratch]), [(1, {"method": "ohpl"}),
                                                                       (-1, {"method": "scratch"})])
    assert sorted(paired["seed"]) == [0, 0] and len(unpaired) == 4
    assert (paired["diff"] == 1.0).all()
    d = stats.paired_difference(pd.concat([ohpl, scratch]), "method", "ohpl", "scratch", by=["arch"],
                                resamples=B).iloc[0]
    assert (d["pairs"], d["unpaired"], d["seeds"]) == (2, 4, 1) and "one seed" in d["flag"]


def test_a_contrast_that_pools_agents_is_refused():
    runs = pd.concat([arch_runs({("a", 0): [1]}, {("a", 0): [0]}, "ohpl"),
                      arch_runs({("a", 0): [1]}, {("a", 0): [1]}, "scratch")])
    with pytest.raises(ValueError, match="pools several agents"):
        stats.paired_difference(runs, "arch", "full", "base")


def test_differences_gives_the_three_contrasts():
    rows = []
    for task, scratch_ok in (("static", 1), ("moving", 0)):
        for arch, ohpl_ok in (("full", 1), ("base", 0)):
            rows.append(runs_of({(o, 0): [ohpl_ok] * 2 for o in "ab"}, task=task, method="ohpl", arch=arch))
            rows.append(runs_of({(o, 0): [scratch_ok] * 2 for o in "ab"}, task=task, method="scratch", arch=arch))
    d = stats.differences(pd.concat(rows), resamples=B)
    assert set(d["contrast"]) == {"OHPL full - base", "OHPL - Scratch", "static - moving"}
    fb = d[d["contrast"] == "OHPL full - base"].set_index("task")["mean"]
    assert fb.to_dict() == {"static": 1.0, "moving": 1.0}
    sm = d[(d["contrast"] == "static - moving") & (d["method"] == "scratch")]["mean"]
    assert (sm == 1.0).all() and len(sm) == 2
    om = d[(d["contrast"] == "OHPL - Scratch") & (d["task"] == "moving")].set_index("arch")["mean"]
    assert om.to_dict() == {"full": 1.0, "base": 0.0}


def test_a_group_without_any_pair_is_reported_not_dropped():
    ohpl = runs_of({("a", 0): [1]}, method="ohpl", arch="aug")
    both = pd.concat([runs_of({("a", 0): [1]}, method=m, arch="full") for m in ("ohpl", "scratch")])
    d = stats.paired_difference(pd.concat([both, ohpl]), "method", "ohpl", "scratch", by=["arch"],
                                resamples=B).set_index("arch")
    assert d.loc["full", "pairs"] == 1 and d.loc["full", "mean"] == 0
    assert d.loc["aug", "pairs"] == 0 and d.loc["aug", "unpaired"] == 1 and np.isnan(d.loc["aug", "mean"])
    assert d.loc["aug", "flag"].startswith("no pair")


def test_unpaired_difference_by_hand():
    # side a: agents 2/4 and 4/4 (mean 0.75); side b: 1/4, 1/4, 1/4 (mean 0.25)
    d = stats.unpaired_difference(([2, 4], [4, 4]), ([1, 1, 1], [4, 4, 4]), resamples=B)
    assert d["mean"] == pytest.approx(0.5) and d["agents"] == (2, 3)
    assert d["low"] < 0.5 < d["high"]
    certain = stats.unpaired_difference(([3, 3], [3, 3]), ([0], [5]), resamples=B)
    assert certain["mean"] == certain["low"] == certain["high"] == 1.0
    with pytest.raises(ValueError, match="both sides"):
        stats.unpaired_difference(([], []), ([1], [2]))


def scores(rows) -> pd.DataFrame:
    """``[(object, arch, seed, k, n)]`` -> agent scores."""
    frame = pd.DataFrame(rows, columns=["object", "arch", "seed", "k", "n"])
    return frame.assign(score=frame["k"] / frame["n"])


def test_stratified_difference_by_hand():
    # stratum (o1, full): a 1.0 and 0.5 against b 0.0 -> +0.75; stratum (o1, base): a 0.5 against b 0.5 -> 0
    a = scores([("o1", "full", 0, 4, 4), ("o1", "full", 1, 2, 4), ("o1", "base", 0, 2, 4), ("o2", "full", 0, 1, 4)])
    b = scores([("o1", "full", 7, 0, 4), ("o1", "base", 7, 2, 4), ("o1", "base", 8, 2, 4)])
    d = stats.stratified_difference(a, b, resamples=B)
    assert d["mean"] == pytest.approx(0.375) and d["strata"] == 2 and d["unmatched"] == 1
    assert d["agents"] == (3, 3) and d["low"] < 0.375 < d["high"]
    certain = stats.stratified_difference(scores([("o1", "full", 0, 3, 3)]), scores([("o1", "full", 9, 0, 3)]),
                                          resamples=B)
    assert certain["mean"] == certain["low"] == certain["high"] == 1.0
    with pytest.raises(ValueError, match="share no stratum"):
        stats.stratified_difference(a[a["object"] == "o2"], b, resamples=B)


def test_resampling_objects_widens_the_interval_by_what_objects_differ():
    # every pair of o1 differs by +1 for sure, every pair of o2 by 0: over pairs the mean is close to
    # 0.5; over objects a resample holds o1 twice, o2 twice or one each: 1, 0 or 0.5
    rows = {(o, s): [1] * 5 for o in ("o1", "o2") for s in range(10)}
    runs = pd.concat([runs_of(rows, arch="full"),
                      runs_of({(o, s): [0 if o == "o1" else 1] * 5 for o, s in rows}, arch="base")])
    paired, _ = stats.pair_scores(runs, [(1.0, {"arch": "full"}), (-1.0, {"arch": "base"})])
    within = stats.bootstrap_contrast(paired, [1.0, -1.0], resamples=B)
    over = stats.bootstrap_contrast(paired, [1.0, -1.0], resamples=B, objects=True)
    assert within["mean"] == over["mean"] == 0.5
    assert 0.25 <= within["low"] < 0.5 < within["high"] <= 0.75
    assert over["low"] == 0.0 and over["high"] == 1.0
    assert stats.mean_interval([1.0, 1.0, 3.0, 3.0], ["o1", "o1", "o2", "o2"], resamples=B) == (1.0, 3.0)
    assert stats.mean_interval([2.0, 2.0], None, resamples=B) == (2.0, 2.0)


def test_probability_of_improvement_by_hand():
    # o1: a's agents 1.0 and 0.5 against b's 0.5: P = (1 + 1/2) / 2 = 0.75; o2: a 0.0 against b 1.0: P = 0
    a = scores([("o1", "full", 0, 4, 4), ("o1", "full", 1, 2, 4), ("o2", "full", 0, 0, 4)])
    b = scores([("o1", "full", 9, 2, 4), ("o2", "full", 9, 4, 4)])
    p = stats.probability_of_improvement(a, b, resamples=B)
    assert p["p"] == pytest.approx(0.375) and p["strata"] == 2 and p["low"] <= 0.375 <= p["high"]
    certain = stats.probability_of_improvement(scores([("o1", "f", 0, 3, 3)]), scores([("o1", "f", 1, 0, 3)]),
                                               resamples=B)
    assert certain["p"] == certain["low"] == certain["high"] == 1.0
    same = stats.probability_of_improvement(scores([("o1", "f", 0, 3, 3)]), scores([("o1", "f", 1, 3, 3)]),
                                            resamples=B)
    assert same["p"] == 0.5  # ties count half


def test_performance_profile_counts_the_agents_above_each_threshold():
    prof = stats.performance_profile([0.2, 0.6, 1.0, 1.0], [0.0, 0.5, 0.99, 1.0], resamples=B)
    assert prof["fraction"].tolist() == [1.0, 0.75, 0.5, 0.0]
    assert (prof["low"] <= prof["fraction"]).all() and (prof["fraction"] <= prof["high"]).all()
    assert prof.loc[0, "low"] == prof.loc[0, "high"] == 1.0
