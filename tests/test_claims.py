"""ohpl.analysis.claims on synthetic runs whose verdicts are known, its loader, and ohpl.analysis.seed_figures."""

import json

import numpy as np
import pandas as pd
import pytest

from ohpl.analysis import claims, seed_figures
from ohpl.analysis.report import STARTS

B = 2000
BOTTOM = ("B", "BL", "BR")
DIFFERENCE_CLAIMS = ["a", "a'", "b", "c", "d", "d'", "e"]


def synth(rule, objects=("o1", "o2", "o3", "o4"), seeds=(0, 1, 2), scratch_seeds=(0, 1, 2)) -> pd.DataFrame:
    """One run per (task, method, arch, object, seed, start), success = rule(task, method, arch, bottom)."""
    rows = [{"task": task, "method": method, "arch": arch, "object": o, "seed": s, "start": st, "light": "left",
             "trial": 0, "success": int(rule(task, method, arch, st in BOTTOM))}
            for task in ("static", "moving") for method in ("ohpl", "scratch") for arch in ("base", "full")
            for o in objects for s in (seeds if method == "ohpl" else scratch_seeds) for st in STARTS]
    return pd.DataFrame(rows)


def paper_like(task, method, arch, bottom):
    if task == "static":
        return method == "scratch" or arch == "full" or not bottom  # the filter fixes OHPL's bottom starts
    if method == "ohpl":
        return arch == "full" or not bottom
    return not bottom  # Scratch: 6/9 on moving objects


def opposite(task, method, arch, bottom):
    if task == "static":
        if method == "scratch":
            return not bottom
        return arch == "base" and bottom  # base better, most at the bottom; bottom beats middle/top
    return method == "scratch" or arch == "base"


def table(runs, **kw):
    return claims.claims_table(runs, resamples=B, filter_share=0.0001, **kw).set_index("claim")


def test_paper_like_runs_support_every_claim():
    t = table(synth(paper_like))
    assert (t.loc[DIFFERENCE_CLAIMS, "verdict"] == "supported").all(), t["verdict"]
    assert t.loc["a", "ours"] == pytest.approx(100 * 3 / 9)
    assert t.loc["a'", "ours"] == pytest.approx(100.0)
    assert t.loc["c", "ours"] == pytest.approx(100 * (3 / 9 + 0) / 2)
    assert t.loc["a", "units"] == 12 and t.loc["e", "units"] == 24
    assert t.loc["c", "units"] == 48 and t.loc["c", "flag"] == "unpaired: 24 agents against 24 in 8 strata"
    assert t.loc["f", "verdict"] == "supported"


def test_opposite_runs_contradict_every_claim():
    t = table(synth(opposite))
    assert (t.loc[DIFFERENCE_CLAIMS, "verdict"] == "contradicted").all(), t["verdict"]
    assert t.loc["b", "ours"] == pytest.approx(-100.0)


def test_equal_runs_support_no_difference_but_are_competitive():
    t = table(synth(lambda *a: True))
    assert (t.loc[["a", "a'", "b", "d", "e"], "verdict"] == "excludes the paper's effect").all()
    assert (t.loc[["a", "a'", "b", "d", "e"], "verdict_objects"] == "excludes the paper's effect").all()
    assert (t.loc[["a", "b"], ["ours", "low", "high"]] == 0).all().all()
    assert t.loc["c", "verdict"] == "supported"


@pytest.mark.parametrize("kind, low, high, paper, expected", [
    ("difference", 1, 5, 4.7, "supported"), ("difference", -5, -1, 4.7, "contradicted"),
    ("difference", -1, 5, 4.7, "inconclusive"), ("difference", -5, -1, -3.0, "supported"),
    ("difference", 0, 5, 4.7, "inconclusive"), ("difference", -1, 3, 4.7, "excludes the paper's effect"),
    ("difference", -2, 1, -3.0, "excludes the paper's effect"), ("difference", -4, 1, -3.0, "inconclusive"),
    ("competitive", -9, 3, 8.6, "supported"), ("competitive", -15, -5, 8.6, "inconclusive"),
    ("competitive", -20, -11, 8.6, "contradicted"),
    ("share", 0.012, 0.012, 0.01, "supported"), ("share", 0.051, 0.051, 0.01, "contradicted"),
    ("band", 8, 12, (7, 15), "supported"), ("band", 5.4, 5.6, (7, 15), "contradicted"),
    ("band", 6, 9, (7, 15), "inconclusive"),
])
def test_verdict_rules(kind, low, high, paper, expected):
    assert claims.verdict(kind, low, high, paper) == expected


def test_one_scratch_seed_pairs_only_seed_zero_and_is_flagged():
    t = table(synth(paper_like, scratch_seeds=(0,)))
    assert t.loc["d", "units"] == 8 and "one seed" in t.loc["d", "flag"]
    # (c) is not paired: every OHPL agent against every Scratch agent of its object and arch
    assert t.loc["c", "units"] == 24 + 8 and t.loc["c", "unpaired"] == 0 and t.loc["c", "seeds"] == 3
    assert t.loc["a", "seeds"] == 3 and t.loc["a", "flag"] == ""


def test_claims_without_scratch_runs_are_not_measured():
    runs = synth(paper_like)
    t = table(runs[runs["method"] == "ohpl"])
    assert (t.loc[["c", "d"], "verdict"] == "not measured").all()
    assert t.loc["c", "flag"].startswith("not measured") and t.loc["c", "units"] == 0
    assert t.loc["a", "verdict"] == "supported"


def test_paper_numbers_from_the_tables():
    p = claims.paper_numbers()
    assert p["a"] == pytest.approx((600.1 - 558.2) / 9)  # Table I, OHPL full and base summed over starts
    assert p["e"] == pytest.approx((524.9 + 504.2) / 12 - (33.3 + 95.9) / 6)
    assert p["b"] == pytest.approx((655.6 - 554.3) / 8)  # Table II, summed over objects


def test_filter_share_is_measured_from_the_network():
    from ohpl.proxy.network import QNetwork, parameter_counts

    t = claims.claims_table(synth(paper_like), resamples=B).set_index("claim")
    assert t.loc["f", "ours"] == pytest.approx(100 * parameter_counts(QNetwork("full"))["filter_share"])
    assert t.loc["f", "verdict"] == claims.verdict("share", t.loc["f", "ours"], t.loc["f", "ours"], 0.01)


@pytest.mark.parametrize("steps, expected", [([8, 10, 12, 9], "supported"), ([5.4, 5.5, 5.6], "contradicted"),
                                             ([3, 12, 3, 12], "inconclusive")])
def test_proxy_steps_claim(steps, expected):
    proxy = pd.DataFrame({"object": "o", "arch": "full", claims.PROXY_STEPS: steps})
    t = table(synth(paper_like), proxy=proxy)
    assert t.loc["g'", "verdict"] == expected
    assert t.loc["g'", "ours"] == pytest.approx(sum(steps) / len(steps)) and t.loc["g'", "units"] == len(steps)
    aug = pd.DataFrame({"object": "o", "arch": "aug", claims.PROXY_STEPS: [20.0, 30.0]})  # not the paper's method
    assert table(synth(paper_like), proxy=pd.concat([proxy, aug])).loc["g'", "units"] == len(steps)
    assert table(synth(paper_like), proxy=aug).loc["g'", "flag"] == "not measured: no OHPL base or full proxy agents"
    with pytest.raises(ValueError, match="lacks column"):
        claims.claims_table(synth(paper_like), proxy=proxy.rename(columns={claims.PROXY_STEPS: "x"}),
                            filter_share=0.0001, resamples=B)


def test_write_claims_csv_and_markdown(tmp_path):
    t = claims.claims_table(synth(paper_like), resamples=B, filter_share=0.0001)
    csv, md = claims.write_claims(t, tmp_path, resamples=B)
    assert pd.read_csv(csv)["verdict"].tolist() == t["verdict"].tolist()
    text = md.read_text()
    assert "Verdict rules" in text and f"{B} resamples" in text
    assert all(f"`{c}`" in text for c in claims.COLUMNS) and "| a' |" in text


# -- loading ---------------------------------------------------------------------------------------------

def episode_rows(n=2, **cols):
    return pd.DataFrame({"light": "left", "start": ["M", "B"][:n], "trial": 0, "success": [1, 0][:n],
                         "steps": 30, "distance": 0.02, **cols})


def test_load_reach_runs_reads_both_layouts(tmp_path):
    run = tmp_path / "run"
    (run / "static_reach").mkdir(parents=True)
    episode_rows(object="mug", method="scratch", arch="base").to_csv(run / "static_reach" / "runs.csv", index=False)
    (run / "static_reach" / "manifest.json").write_text(json.dumps({"params": {"seed": 3}}))
    (run / "moving_reach" / "runs").mkdir(parents=True)
    episode_rows().to_csv(run / "moving_reach" / "runs" / "ohpl_full_cup-H_s1.csv", index=False)
    spread = tmp_path / "spread"
    spread.mkdir()
    episode_rows().to_csv(spread / "cup-H_base_s2_static.csv", index=False)
    runs = claims.load_reach_runs([run, spread])
    got = runs.groupby(["task", "method", "arch", "object", "seed"]).size().to_dict()
    assert got == {("static", "scratch", "base", "mug", 3): 2, ("moving", "ohpl", "full", "cup-H", 1): 2,
                   ("static", "ohpl", "base", "cup-H", 2): 2}
    with pytest.raises(ValueError, match="episode found twice"):
        claims.load_reach_runs([spread, spread])
    (run / "static_reach" / "runs").mkdir()  # a model's cache beside the stage's runs.csv is not read again
    episode_rows(object="mug", method="scratch", arch="base").to_csv(run / "static_reach" / "runs" / "x.csv")
    assert len(claims.load_reach_runs([run])) == 4


def test_load_reach_runs_refuses_what_it_cannot_place(tmp_path):
    with pytest.raises(ValueError, match="no reach runs"):
        claims.load_reach_runs(tmp_path)
    (tmp_path / "static_reach").mkdir()
    episode_rows(object="mug", method="ohpl", arch="base").to_csv(tmp_path / "static_reach" / "runs.csv", index=False)
    with pytest.raises(ValueError, match="no seed column"):
        claims.load_reach_runs(tmp_path)


# -- figures ----------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_seed_figures_are_written(tmp_path):
    paths = seed_figures.save_figures(synth(paper_like, objects=("o1", "o2")), tmp_path, "quick", resamples=200)
    names = sorted(p.name for p in paths)
    assert names == sorted(f"{n}.{e}" for n in ("table1_over_agents", "table2_over_agents", "seed_spread",
                                                "full_minus_base") for e in ("png", "pdf"))
    assert all(p.read_bytes()[:4] in (b"\x89PNG", b"%PDF") for p in paths)
    with pytest.raises(ValueError, match="no moving runs"):
        seed_figures.table2_figure(synth(paper_like).query("task == 'static'"))
    aug = with_aug(synth(paper_like, objects=("o1", "o2")), {"o1": 9, "o2": 7}, static_success=1)
    alone = seed_figures.save_figures(aug[aug["arch"] == "aug"], tmp_path / "aug", "quick", resamples=200)
    assert sorted(p.stem for p in alone)[::2] == ["seed_spread", "table1_over_agents", "table2_over_agents"]


def test_table_over_agents_has_ours_and_the_papers(tmp_path):
    long, md = seed_figures.table_over_agents(synth(paper_like), "static", resamples=200)
    ohpl_base = long[(long["method"] == "OHPL") & (long["arch"] == "base")].set_index("start")
    assert ohpl_base.loc["B", "mean"] == 0 and ohpl_base.loc["M", "mean"] == 100
    assert ohpl_base.loc["M", "agents"] == 12 and ohpl_base.loc["BL", "paper_success"] == 8.3
    assert "| OHPL | base | ours | 100.0 [100.0, 100.0] (12) |" in md
    every = ohpl_base.loc["all"]  # each agent over its 9 starts: 6 of 9 succeed
    assert every["mean"] == pytest.approx(100 * 6 / 9) and every["agents"] == 12
    assert every["paper_success"] == pytest.approx(62.0, abs=0.05) and np.isnan(every["paper_se"])
    paths = seed_figures.write_tables(synth(paper_like), tmp_path, resamples=200)
    assert sorted(p.name for p in paths) == ["table1_over_agents.csv", "table1_over_agents.md",
                                              "table2_over_agents.csv", "table2_over_agents.md"]


def with_aug(runs: pd.DataFrame, moving_success: dict, static_success: int, seeds=(100, 101, 102)) -> pd.DataFrame:
    """``runs`` plus OHPL-aug agents: per object, moving runs succeed when the start index is below
    ``moving_success[object]`` (of 9); static runs all succeed or all fail."""
    rows = [{"task": task, "method": "ohpl", "arch": "aug", "object": o, "seed": s, "start": st, "light": "left",
             "trial": 0, "success": int(i < moving_success[o]) if task == "moving" else static_success}
            for task in ("static", "moving") for o in moving_success for s in seeds for i, st in enumerate(STARTS)]
    return pd.concat([runs, pd.DataFrame(rows)], ignore_index=True)


def test_preregistered_aug_criteria_are_rows_of_their_own():
    base = synth(paper_like)
    runs = with_aug(base, {"o1": 9, "o2": 9, "o3": 8, "o4": 7}, static_success=1)  # o4: 7/9 = 77.8 % < 80
    t = table(runs)
    assert t.loc[["h o1", "h o2", "h o3"], "verdict"].eq("met").all() and t.loc["h o4", "verdict"] == "not met"
    assert t.loc["h o4", "ours"] == pytest.approx(100 * 7 / 9) and t.loc["h o4", "units"] == 3
    assert t.loc["h", "verdict"] == "not met" and t.loc["h", "contrast"].endswith("3")
    # static: aug 100 % against OHPL-full's 100 % under paper_like: the difference is 0, met
    assert t.loc["i", "ours"] == pytest.approx(0.0) and t.loc["i", "verdict"] == "met"
    assert (t.loc["i", "units"], t.loc["i", "unpaired"]) == (12, 12)
    # the paper's claims ignore the aug agents
    plain = table(base)
    assert t.loc[DIFFERENCE_CLAIMS, "ours"].tolist() == pytest.approx(plain.loc[DIFFERENCE_CLAIMS, "ours"].tolist())
    assert table(with_aug(base, {o: 9 for o in ("o1", "o2")}, static_success=0)).loc["i", "verdict"] == "not met"


def test_aug_runs_alone_measure_their_own_criteria_and_not_the_comparison():
    base = synth(paper_like)
    aug = with_aug(base, {"o1": 9, "o2": 7}, static_success=1)
    t = table(aug[aug["arch"] == "aug"])  # OHPL-aug's run folder read on its own
    assert t.loc["h o1", "verdict"] == "met" and t.loc["h o2", "verdict"] == "not met"
    assert t.loc["i", "verdict"] == "not measured" and t.loc["i", "flag"].startswith("not measured")
    static_only = aug[(aug["arch"] == "aug") & (aug["task"] == "static")]
    assert table(static_only).loc["h", "verdict"] == "not measured"


def test_a_smoke_runs_claims_are_labelled(tmp_path):
    t = claims.claims_table(synth(paper_like), resamples=B, filter_share=0.0001)
    smoke = claims.write_claims(t, tmp_path / "quick", resamples=B, preset="quick")[1].read_text()
    paper = claims.write_claims(t, tmp_path / "paper", resamples=B)[1].read_text()
    assert "QUICK SMOKE RUN — not paper scale: these verdicts test the pipeline" in smoke
    assert "SMOKE" not in paper


def test_d_without_the_baseball_leaves_its_runs_out():
    runs = synth(paper_like, objects=("baseball", "o2", "o3"))
    lost = (runs["object"] == "baseball") & (runs["method"] == "scratch") & (runs["task"] == "moving")
    runs.loc[lost, "success"] = 0  # Scratch never reaches the floating baseball
    t = table(runs)
    assert t.loc["d", "units"] == 18 and t.loc["d'", "units"] == 12
    assert t.loc["d", "ours"] == pytest.approx(100 * (1 - (2 * 6 / 9) / 3))
    assert t.loc["d'", "ours"] == pytest.approx(100 * (1 - 6 / 9))
    assert t.loc["d'", "paper"].startswith("+24.1")  # Table II's Scratch mean without its baseball column


def test_the_goal_distance_claim_is_the_oracles_mean_over_captures():
    oracle = pd.DataFrame({"object": ["o1"] * 3 + ["o2"] * 3, "steps": [7, 8, 9, 9, 10, 11]})
    t = table(synth(paper_like), oracle=oracle)
    assert t.loc["g", "ours"] == pytest.approx(9.0) and t.loc["g", "units"] == 2
    assert t.loc["g", "verdict"] == "supported" and (t.loc["g", "low"], t.loc["g", "high"]) == (8.0, 10.0)
    near = table(synth(paper_like), oracle=oracle.assign(steps=[5, 6, 5, 6, 6, 5]))
    assert near.loc["g", "verdict"] == "contradicted"
    assert "g" not in table(synth(paper_like)).index  # no captures: no row


def with_arch(runs: pd.DataFrame, arch: str, moving_success: int) -> pd.DataFrame:
    """``runs`` and an OHPL arch of its own (seeds 50-52) whose moving runs all succeed or all fail."""
    extra = synth(lambda task, *_: task == "static" or bool(moving_success), seeds=(50, 51, 52))
    extra = extra[extra["method"] == "ohpl"].drop_duplicates(["task", "object", "seed", "start"]).assign(arch=arch)
    return pd.concat([runs, extra], ignore_index=True)


def test_archs_beyond_the_papers_are_compared_with_full_scratch_and_each_other():
    runs = with_arch(with_arch(synth(paper_like), "aug", 1), "drq", 0)
    t = table(runs)
    assert {"k OHPL-aug - OHPL-full", "k OHPL-aug - Scratch", "k OHPL-drq - OHPL-full", "k OHPL-drq - Scratch",
            "k OHPL-aug - OHPL-drq"} <= set(t.index)
    assert t.loc["k OHPL-aug - OHPL-drq", "ours"] == 100 and t.loc["k OHPL-aug - OHPL-drq", "verdict"] == "higher"
    assert t.loc["k OHPL-aug - OHPL-drq", "p_improvement"] == 1.0
    assert t.loc["k OHPL-drq - Scratch", "verdict"] == "lower" and t.loc["k OHPL-drq - Scratch", "p_improvement"] == 0.0
    assert t.loc["k OHPL-aug - OHPL-full", "units"] == 12 + 12  # every agent of each side, 4 objects x 3 seeds
    assert t.loc["a", "p_improvement"] > 0.5 and np.isnan(t.loc["d", "p_improvement"])


def test_the_fields_summaries_of_every_model(tmp_path):
    from ohpl.analysis import field

    runs = with_arch(synth(paper_like), "aug", 1)
    table = field.improvement_table(runs, resamples=B).set_index(["task", "x", "y"])
    moving = table.loc["moving"]
    assert list(moving.index) == [("OHPL-full", "OHPL-base"), ("OHPL-full", "Scratch"), ("OHPL-aug", "OHPL-full"),
                                  ("OHPL-aug", "Scratch")]
    # moving: every full agent succeeds everywhere (1.0), every base agent at 6 of 9 starts: P = 1
    assert moving.loc[("OHPL-full", "OHPL-base"), "p"] == 1.0 and moving.loc[("OHPL-full", "OHPL-base"), "objects"] == 4
    assert moving.loc[("OHPL-aug", "OHPL-full"), "p"] == 0.5  # both always succeed: ties
    paths = field.write_field(runs, tmp_path, "dev", ["o1"], "test set", tmp_path)
    assert sorted(p.name for p in paths) == sorted(
        ["probability_of_improvement.csv", "probability_of_improvement.md", "probability_of_improvement.png",
         "probability_of_improvement.pdf", "performance_profile.png", "performance_profile.pdf"])
    assert pd.read_csv(tmp_path / "probability_of_improvement.csv").shape[0] == 8


def test_the_view_difference_of_each_start_from_the_committed_captures(tmp_path):
    from pathlib import Path

    from ohpl.analysis import view_difference

    paper = Path(__file__).resolve().parent.parent / "results" / "paper"
    views = view_difference.view_table([paper]).set_index(["object", "start"])
    assert len(views) == 8 * 9
    assert (views.xs("M", level="start")["view_difference"] == 0).all()  # M's view is I
    assert (views.drop(index="M", level="start")["view_difference"] > 0).all()
    assert views.xs("BL", level="start")["shift_px"].between(47, 51).all()  # about 35 px right and 35 up
    runs = synth(paper_like, objects=("mug", "can"))
    paths = view_difference.write_view_difference([paper], runs, tmp_path, "dev", None, tmp_path)
    assert {p.name for p in paths} == {"view_difference.csv", "view_difference.md", "view_difference.png",
                                       "view_difference.pdf"}
