"""The paper's claims against the study's agents: a table computed from the runs, never typed.

Each claim is a paired contrast over agents (``ohpl.analysis.stats``) or a measured quantity, beside the
number the paper's Tables I and II or its text give (``ohpl.analysis.paper``), with a verdict by the rule
of its kind (``RULES``). ``load_reach_runs`` reads the reach runs of one or more run folders.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ohpl.analysis import stats
from ohpl.analysis.paper import BOTTOM, MIDDLE_TOP, PAPER_SHARE, PAPER_STEPS, PAPER_TABLE1, PAPER_TABLE2
from ohpl.analysis.report import markdown_table, stamp_text
from ohpl.provenance.layout import REACH_TASKS, parse_run_name, parse_spread_name
from ohpl.provenance.manifest import atomic_write, write_text
from ohpl.proxy.defaults import AUG_ARCH

COMPETITIVE_MARGIN = 10.0  # percentage points: "competitive" = at most this far below Scratch
SHARE_FACTOR = 2.0  # "about X %": within a factor of this of X
PROXY_STEPS = "mean_steps_to_J>0.8"

RULES = {
    "difference": "supported when the 95 % interval excludes 0 in the paper's direction, contradicted when it "
                  "excludes 0 the other way; an interval that contains 0 excludes the paper's effect when it "
                  "also excludes the paper's number, otherwise it is inconclusive",
    "competitive": f"non-inferiority with a {COMPETITIVE_MARGIN:g} pp margin: supported when the interval's "
                   f"low end is above -{COMPETITIVE_MARGIN:g} pp, contradicted when its high end is below it, "
                   "otherwise inconclusive",
    "share": f"a parameter count has no sampling error: supported when within a factor {SHARE_FACTOR:g} of the "
             "paper's share, otherwise contradicted",
    "band": "supported when the 95 % interval lies inside the paper's range, contradicted when it lies wholly "
            "outside, otherwise inconclusive",
    "comparison": "beyond the paper, no paper number: higher when the 95 % interval is above 0, lower when below, "
                  "otherwise inconclusive",
    "pre-registered": "OHPL-aug's criteria as committed before its first run (docs/OHPL_AUG_PREREGISTRATION.md): "
                      "met when the mean over agents reaches the criterion, otherwise not met (not measured "
                      "without the runs it compares); the interval is reported beside it",
}
AUG_MOVING_FLOOR = 80.0  # %: criterion 1, moving success on every object
PREREGISTRATION = "docs/OHPL_AUG_PREREGISTRATION.md"
COLUMNS = {
    "claim": "claim id", "statement": "the paper's words", "source": "where the paper says it",
    "contrast": "what is measured (pp: percentage points of success)",
    "paper": "the paper's number (from the means over Table I's starts or Table II's objects)",
    "ours": "our mean over agents or pairs", "low": "95 % interval, low", "high": "95 % interval, high",
    "units": "agents, or pairs of agents (by object and seed unless the contrast says otherwise)",
    "seeds": "distinct seeds among them", "unpaired": "units left out for want of a partner",
    "verdict": "by the rule of the claim's kind", "kind": "the rule applied (see the note)",
    "flag": "what limits the interval",
    "low_objects": "95 % interval with the objects resampled too (a third level), low",
    "high_objects": "the same, high", "verdict_objects": "the verdict that interval gives",
    "p_improvement": "of a comparison of two models: P(X > Y), the chance that an agent of the first scores above "
                     "one of the second of the same object (and arch), ties half (rliable)",
    "p_low": "its 95 % interval, low", "p_high": "its 95 % interval, high",
}


# -- loading ---------------------------------------------------------------------------------------------

NOT_MEASURED = {"ours": np.nan, "low": np.nan, "high": np.nan, "units": 0, "seeds": 0, "unpaired": 0,
                "low_objects": np.nan, "high_objects": np.nan, "p_improvement": np.nan, "p_low": np.nan,
                "p_high": np.nan}
RUN_KEY = ["task", "method", "arch", "object", "seed", "start", "light", "trial"]


def _fill(df: pd.DataFrame, meta: dict, path: Path) -> pd.DataFrame:
    for col, val in meta.items():
        if col not in df.columns:
            if val is None:
                raise ValueError(f"{path}: no {col} column and none in its name or manifest")
            df[col] = int(val) if col == "seed" else val
    return df


def _manifest_seed(stage: Path):
    try:
        return json.loads((stage / "manifest.json").read_text())["params"]["seed"]
    except (OSError, KeyError, TypeError, ValueError):
        return None


def _read_stage(stage: Path, task: str) -> list[pd.DataFrame]:
    """The stage's ``runs.csv`` (every model of the stage), else its per-model ``runs/*.csv``."""
    if (stage / "runs.csv").is_file():
        return [_fill(pd.read_csv(stage / "runs.csv"), {"task": task, "seed": _manifest_seed(stage)},
                      stage / "runs.csv")]
    frames = []
    for path in sorted((stage / "runs").glob("*.csv")) if (stage / "runs").is_dir() else []:
        meta = parse_run_name(path.name) or {}
        meta = {"method": meta.get("method"), "arch": meta.get("arch"), "object": meta.get("object"),
                "seed": meta.get("seed") or _manifest_seed(stage), "task": task}
        frames.append(_fill(pd.read_csv(path), meta, path))
    return frames


def load_reach_runs(run_dirs) -> pd.DataFrame:
    """The reach runs of one or more folders as one frame (one row an episode, with ``task``,
    ``method``, ``arch``, ``object`` and ``seed``). A folder holds ``static_reach/`` and
    ``moving_reach/`` (``runs.csv``, or without it ``runs/<method>_<arch>_<object>[_s<seed>].csv``), or
    flat ``<object>_<arch>_s<seed>_<static|moving>.csv`` files of OHPL agents. Columns the files
    lack come from their names, else from the stage manifest's seed. An episode found twice is
    refused."""
    run_dirs = [run_dirs] if isinstance(run_dirs, (str, Path)) else list(run_dirs)
    frames = []
    for d in map(Path, run_dirs):
        found = [f for sub, task in REACH_TASKS.items() if (d / sub).is_dir() for f in _read_stage(d / sub, task)]
        for path in sorted(d.glob("*.csv")) if not found else []:
            meta = parse_spread_name(path.name)
            if meta:
                found.append(_fill(pd.read_csv(path), {"method": "ohpl", **meta}, path))
        if not found:
            raise ValueError(f"{d}: no reach runs (static_reach/, moving_reach/ or "
                             "<object>_<arch>_s<seed>_<static|moving>.csv)")
        frames += found
    runs = pd.concat(frames, ignore_index=True)
    runs["seed"] = runs["seed"].astype(int)
    missing = [c for c in RUN_KEY + ["success"] if c not in runs.columns]
    if missing:
        raise ValueError(f"reach runs lack column(s) {', '.join(missing)}")
    dup = runs.duplicated(RUN_KEY)
    if dup.any():
        first = runs.loc[dup, RUN_KEY].iloc[0].to_dict()
        raise ValueError(f"episode found twice in {', '.join(map(str, run_dirs))}: {first}")
    return runs


# -- the paper's numbers -------------------------------------------------------------------------------

WITHOUT_BASEBALL = ("baseball",)  # (d'): the one object floating on a small platform in I


def _paper_mean(table, models, keys) -> float:
    return float(np.mean([table[m][k][0] for m in models for k in keys]))


def paper_sides() -> dict:
    """Each claim's two sides from the paper's Tables I and II (means of success %): the claim's
    number is the first minus the second, in percentage points. Table I has no objects: (d')
    leaves the baseball out of Table II's side only."""
    ohpl = [("OHPL", "base"), ("OHPL", "full")]
    scratch = [("Scratch", "base"), ("Scratch", "full")]
    starts, objects = MIDDLE_TOP + BOTTOM, list(PAPER_TABLE2[ohpl[0]])
    t1 = lambda models, keys=starts: _paper_mean(PAPER_TABLE1, models, keys)  # noqa: E731
    t2 = lambda models, keys=objects: _paper_mean(PAPER_TABLE2, models, keys)  # noqa: E731
    full, base = [ohpl[1]], [ohpl[0]]
    return {
        "a": (t1(full), t1(base)),
        "a'": (t1(full, BOTTOM) - t1(base, BOTTOM), t1(full, MIDDLE_TOP) - t1(base, MIDDLE_TOP)),
        "b": (t2(full), t2(base)),
        "c": (t2(ohpl), t2(scratch)),
        "d": (t1(scratch), t2(scratch)),
        "d'": (t1(scratch), t2(scratch, [o for o in objects if o not in WITHOUT_BASEBALL])),
        "e": (t1(ohpl, MIDDLE_TOP), t1(ohpl, BOTTOM)),
    }


def paper_numbers() -> dict:
    """Each claim's number from the paper's tables (pp)."""
    return {claim: first - second for claim, (first, second) in paper_sides().items()}


# -- claims ------------------------------------------------------------------------------------------------

PAPER_ARCHS = {"arch": ("base", "full")}  # the paper's claims are about its two archs, never OHPL-aug
OHPL, STATIC, MOVING = {"method": "ohpl", **PAPER_ARCHS}, {"task": "static"}, {"task": "moving"}
PAIR_ARCH = ("object", "arch", "seed")
STRATA = ("object", "arch")


@dataclass(frozen=True)
class Claim:
    """A claim's row heading: its id, the paper's words and where, what is measured, the rule's kind."""

    claim: str
    statement: str
    source: str
    contrast: str
    kind: str


@dataclass(frozen=True)
class Contrast(Claim):
    """A claim measured as a contrast: ``terms`` (weight, selection) paired by ``pair_on``, or with
    ``pair_on=None`` the first term's agents against the second's, stratified by ``strata``
    (methods whose seed numbers mean nothing across them); ``drop_objects`` left out; with
    ``improvement``, the probability of improvement of the first term's agents over the second's."""

    pair_on: tuple | None
    terms: tuple
    drop_objects: tuple = ()
    strata: tuple = STRATA  # of an unpaired contrast
    improvement: bool = False  # a comparison of two models on one task: P(X > Y) beside it


_D_TERMS = ((1, {**STATIC, "method": "scratch"}), (-1, {**MOVING, "method": "scratch"}))
_D_STATEMENT = "Scratch models show significant performance decrease when they are deployed to the moving object " \
               "reaching task"
CONTRASTS = [
    Contrast("a", "OHPL-full, with the additional dynamic filter, records better success rates than OHPL-base on "
             "average", "Sec. IV-C, Table I", "OHPL static success, full - base (pp)", "difference", stats.PAIR_ON,
             ((1, {**OHPL, **STATIC, "arch": "full"}), (-1, {**OHPL, **STATIC, "arch": "base"})), improvement=True),
    Contrast("a'", "... by achieving better performance in bottom cases", "Sec. IV-C, Table I",
             "OHPL static full - base at B/BL/BR minus at the middle and top starts (pp)", "difference",
             stats.PAIR_ON, ((1, {**OHPL, **STATIC, "arch": "full", "start": BOTTOM}),
                             (-1, {**OHPL, **STATIC, "arch": "base", "start": BOTTOM}),
                             (-1, {**OHPL, **STATIC, "arch": "full", "start": MIDDLE_TOP}),
                             (1, {**OHPL, **STATIC, "arch": "base", "start": MIDDLE_TOP}))),
    Contrast("b", "the network has better generalisation when the agent is deployed to perform static and moving "
             "object reaching task", "Sec. V, Table II", "OHPL moving success, full - base (pp)", "difference",
             stats.PAIR_ON, ((1, {**OHPL, **MOVING, "arch": "full"}), (-1, {**OHPL, **MOVING, "arch": "base"})),
             improvement=True),
    Contrast("c", "OHPL agents ... generally show good performance and are competitive to the Scratch agents",
             "Sec. IV-C, Table II", "moving success, OHPL - Scratch, every agent of both archs against every "
             "agent of the other method, stratified by object and arch (pp)", "competitive", None,
             ((1, {**MOVING, **OHPL}), (-1, {**MOVING, "method": "scratch"})), improvement=True),
    Contrast("d", _D_STATEMENT, "Sec. IV-C, Tables I-II",
             "Scratch success, static - moving, both archs, paired by object, arch, seed (pp)", "difference",
             PAIR_ARCH, _D_TERMS),
    Contrast("d'", _D_STATEMENT, "Sec. IV-C, Tables I-II", "(d) on the objects other than the baseball (pp)",
             "difference", PAIR_ARCH, _D_TERMS, WITHOUT_BASEBALL),
    Contrast("e", "The OHPL agents ... show good results when the initial position is top ... or middle ..., "
             "while showing low success rates in bottom cases", "Sec. IV-C, Table I",
             "OHPL static success, middle and top starts - bottom starts, both archs, paired by object, arch, "
             "seed (pp)", "difference", PAIR_ARCH,
             ((1, {**OHPL, **STATIC, "start": MIDDLE_TOP}), (-1, {**OHPL, **STATIC, "start": BOTTOM}))),
]


def verdict(kind: str, low: float, high: float, paper: float | tuple) -> str:
    """The verdict of ``RULES[kind]`` for our interval [low, high] against the paper's number or range."""
    if kind == "difference":
        sign = 1.0 if paper >= 0 else -1.0
        lo, hi = sorted((sign * low, sign * high))
        if lo > 0 or hi < 0:
            return "supported" if lo > 0 else "contradicted"
        return "inconclusive" if lo <= abs(paper) <= hi else "excludes the paper's effect"
    if kind == "competitive":
        return ("supported" if low > -COMPETITIVE_MARGIN else "contradicted" if high < -COMPETITIVE_MARGIN
                else "inconclusive")
    if kind == "comparison":
        return "higher" if low > 0 else "lower" if high < 0 else "inconclusive"
    if kind == "share":
        return "supported" if paper / SHARE_FACTOR <= low and high <= paper * SHARE_FACTOR else "contradicted"
    lo_p, hi_p = paper
    return "supported" if lo_p <= low and high <= hi_p else "contradicted" if high < lo_p or low > hi_p \
        else "inconclusive"


def _row(spec: Claim, paper, paper_text, ours: dict, flag: str) -> dict:
    measured = bool(ours["units"])
    result = verdict(spec.kind, ours["low"], ours["high"], paper) if measured else "not measured"
    robust = (verdict(spec.kind, ours["low_objects"], ours["high_objects"], paper)
              if measured and not np.isnan(ours["low_objects"]) else "not measured")
    return {"claim": spec.claim, "statement": spec.statement, "source": spec.source, "contrast": spec.contrast,
            "paper": paper_text, **{k: ours[k] for k in ("ours", "low", "high", "units", "seeds", "unpaired")},
            "verdict": result, "kind": spec.kind, "flag": flag,
            **{k: ours[k] for k in ("low_objects", "high_objects")}, "verdict_objects": robust,
            **{k: ours.get(k, np.nan) for k in ("p_improvement", "p_low", "p_high")}}


def _paired(runs, spec: Contrast, resamples, seed) -> tuple[dict, str]:
    paired, unpaired = stats.pair_scores(runs, spec.terms, spec.pair_on)
    weights = [w for w, _ in spec.terms]
    res = stats.bootstrap_contrast(paired, weights, resamples, seed)
    wide = stats.bootstrap_contrast(paired, weights, resamples, seed, objects=True)
    seeds = int(paired["seed"].nunique()) if "seed" in paired else 1
    ours = {"ours": 100 * res["mean"], "low": 100 * res["low"], "high": 100 * res["high"], "units": res["pairs"],
            "seeds": seeds, "unpaired": len(unpaired), "low_objects": 100 * wide["low"],
            "high_objects": 100 * wide["high"]}
    return ours, stats.interval_flag(res["pairs"], seeds, "pair")


def _stratified(runs, spec: Contrast, resamples, seed) -> tuple[dict, str]:
    sides = [stats.agent_scores(runs[stats.select(runs, where)]) for _, where in spec.terms]
    res = stats.stratified_difference(*sides, spec.strata, resamples, seed)
    wide = stats.stratified_difference(*sides, spec.strata, resamples, seed, objects=True)
    seeds = int(pd.concat(sides)["seed"].nunique())
    ours = {"ours": 100 * res["mean"], "low": 100 * res["low"], "high": 100 * res["high"],
            "units": sum(res["agents"]), "seeds": seeds, "unpaired": res["unmatched"],
            "low_objects": 100 * wide["low"], "high_objects": 100 * wide["high"]}
    return ours, f"unpaired: {res['agents'][0]} agents against {res['agents'][1]} in {res['strata']} strata"


def _contrast_row(runs, spec: Contrast, sides, resamples, seed):
    paper = sides[0] - sides[1]
    text = BEYOND if spec.kind == "comparison" else f"{paper:+.1f} = {sides[0]:.1f} - {sides[1]:.1f}" \
        if spec.claim != "a'" else f"{paper:+.1f} = ({sides[0]:+.1f}) - ({sides[1]:+.1f})"
    if spec.drop_objects and "object" in runs.columns:
        runs = runs[~runs["object"].isin(spec.drop_objects)]
    absent = [where for _, where in spec.terms if not stats.selects(runs, where)]
    if absent:  # a claim whose runs the study lacks is reported as not measured
        return _row(spec, paper, text, NOT_MEASURED, f"not measured: no runs with {absent[0]}")
    ours, flag = (_paired if spec.pair_on else _stratified)(runs, spec, resamples, seed)
    if spec.improvement:
        ours = {**ours, **_improvement(runs, spec, resamples, seed)}
    return _row(spec, paper, text, ours, flag)


def _improvement(runs, spec: Contrast, resamples, seed) -> dict:
    """P(X > Y) of the first term's agents over the second's, per object (and arch where both
    sides pool their archs, as in (c))."""
    a, b = (stats.agent_scores(runs[stats.select(runs, where)]) for _, where in spec.terms)
    strata = ("object", "arch") if a["arch"].nunique() > 1 and b["arch"].nunique() > 1 else ("object",)
    p = stats.probability_of_improvement(a, b, strata, resamples, seed)
    return {"p_improvement": p["p"], "p_low": p["low"], "p_high": p["high"]}


BEYOND = "— (beyond the paper)"


def comparison_specs(runs: pd.DataFrame) -> list[Contrast]:
    """(k): every OHPL arch beyond the paper's (OHPL-aug, the augmentation baselines) against
    OHPL-full and against Scratch on moving objects, and against each other, stratified by object."""
    beyond = sorted(set(runs.loc[runs["method"] == "ohpl", "arch"]) - set(PAPER_ARCHS["arch"]))
    names = [f"OHPL-{a}" for a in beyond]
    where = {"OHPL-full": {"method": "ohpl", "arch": "full"}, "Scratch": {"method": "scratch"},
             **{name: {"method": "ohpl", "arch": a} for name, a in zip(names, beyond)}}
    return [Contrast(f"k {name} - {other}", f"{name} reaches moving objects more often than {other}", BEYOND,
                     f"moving success, {name} - {other}, every agent against every agent of its object (pp)",
                     "comparison", None, ((1, {**MOVING, **where[name]}), (-1, {**MOVING, **where[other]})),
                     strata=("object",), improvement=True)
            for i, name in enumerate(names) for other in ["OHPL-full", "Scratch", *names[i + 1:]]]


SHARE = Claim("f", "the dynamic filter makes 0.01% parameter increase to the total number of parameters",
              "Sec. IV-B, Sec. V", "dynamic filter's share of the full network's parameters (%)", "share")
STEPS_BAND = f"{PAPER_STEPS[0]:g}-{PAPER_STEPS[1]:g}"


def _share_row(share_pct: float):
    ours = {"ours": share_pct, "low": share_pct, "high": share_pct, "units": 1, "seeds": 0, "unpaired": 0,
            "low_objects": share_pct, "high_objects": share_pct}  # no sampling error at any level
    return _row(SHARE, PAPER_SHARE, f"{PAPER_SHARE:g}", ours, "exact count")


def _band_row(spec: Claim, values: pd.DataFrame, column: str, resamples: int, seed: int, flag: str):
    """Mean of ``column`` over ``values``' rows (agents or captures), resampled over them, and over
    objects then them; ``units``: rows, ``seeds``: distinct seeds."""
    x = values[column].to_numpy(dtype=float)
    low, high = stats.mean_interval(x, None, resamples, seed)
    low_o, high_o = stats.mean_interval(x, values["object"].to_numpy(), resamples, seed)
    seeds = int(values["seed"].nunique()) if "seed" in values.columns else 0  # 0: not agents
    ours = {"ours": float(x.mean()), "low": low, "high": high, "units": len(x), "seeds": seeds, "unpaired": 0,
            "low_objects": low_o, "high_objects": high_o}
    return _row(spec, PAPER_STEPS, STEPS_BAND, ours, flag + ("; one seed" if seeds == 1 else ""))


def _steps_row(proxy: pd.DataFrame, column: str, resamples: int, seed: int):
    if column not in proxy.columns:
        raise ValueError(f"the proxy table lacks column {column!r}")
    spec = Claim("g'", "the localisation can be achieved in 7-15 steps", "Sec. IV-A",
                 f"proxy agents' mean steps to success ({column})", "band")
    done = proxy.dropna(subset=[column])
    if done.empty:  # no agent ever succeeded on the proxy (e.g. a smoke run), or only OHPL-aug's
        why = "no proxy agent succeeded" if len(proxy) else "no OHPL base or full proxy agents"
        return _row(spec, PAPER_STEPS, STEPS_BAND, NOT_MEASURED, f"not measured: {why}")
    return _band_row(spec, done, column, resamples, seed, "agents' mean steps resampled over agents")


def _distance_row(oracle: pd.DataFrame, resamples: int, seed: int):
    """(g): how far the proxy's starts lie from the goal, as the oracle policy walks it."""
    spec = Claim("g", "the goal in our environment is around 7-15 steps far away", "Sec. III-D",
                 "the oracle policy's mean steps to success from the proxy's start boxes, per capture", "band")
    per_capture = oracle.groupby("object", sort=True)["steps"].mean().reset_index()
    return _band_row(spec, per_capture, "steps", resamples, seed,
                     f"captures' means over {len(oracle) // max(len(per_capture), 1)} starts each, resampled "
                     "over captures; a property of the protocol, not of agents")


def claims_table(runs: pd.DataFrame, proxy: pd.DataFrame | None = None, filter_share: float | None = None,
                 oracle: pd.DataFrame | None = None, resamples: int = stats.RESAMPLES, seed: int = 0) -> pd.DataFrame:
    """One row per claim (columns: ``COLUMNS``). ``runs``: reach runs of both tasks (``load_reach_runs``);
    ``proxy``: one row per proxy agent with ``PROXY_STEPS``; ``filter_share``: the filter's share of
    the full network's parameters (a fraction), measured from ``ohpl.proxy.network`` when not given;
    ``oracle``: the oracle's steps to success (``object``, ``steps``) from the run's proxy starts."""
    if filter_share is None:
        from ohpl.proxy.network import QNetwork, parameter_counts  # deferred: PyTorch

        filter_share = parameter_counts(QNetwork("full"))["filter_share"]
    sides = paper_sides()
    rows = [_contrast_row(runs, spec, sides[spec.claim], resamples, seed) for spec in CONTRASTS]
    rows.append(_share_row(100 * filter_share))
    if oracle is not None:
        rows.append(_distance_row(oracle, resamples, seed))
    if proxy is not None:  # the paper's claim, of OHPL base and full: OHPL-aug's agents have rows of their own
        paper_archs = proxy[proxy["arch"] != AUG_ARCH] if "arch" in proxy.columns else proxy
        rows.append(_steps_row(paper_archs, PROXY_STEPS, resamples, seed))
    rows += [_contrast_row(runs, spec, (np.nan, np.nan), resamples, seed) for spec in comparison_specs(runs)]
    if stats.selects(runs, {"method": "ohpl", "arch": AUG_ARCH}):
        rows += preregistered_aug_rows(runs, resamples, seed)
    return pd.DataFrame(rows, columns=list(COLUMNS))


def _agents(runs: pd.DataFrame, where: dict) -> pd.DataFrame | None:
    """Each selected agent's score, or None when ``runs`` has none of ``where``."""
    return stats.agent_scores(runs[stats.select(runs, where)]) if stats.selects(runs, where) else None


def preregistered_aug_rows(runs: pd.DataFrame, resamples: int = stats.RESAMPLES, seed: int = 0) -> list[dict]:
    """OHPL-aug's pre-registered criteria: (h) moving success at least ``AUG_MOVING_FLOOR`` % on every
    object (one row per object and one for all), (i) static success no lower than OHPL-full's
    (different seeds: an unpaired difference)."""
    aug = {"method": "ohpl", "arch": AUG_ARCH}
    rows, met = [], []
    moving = _agents(runs, {**aug, **MOVING})
    for obj, g in moving.groupby("object", sort=False) if moving is not None else ():
        cell = stats.bootstrap_cell(g["k"], g["n"], resamples, seed)
        ok = 100 * cell["mean"] >= AUG_MOVING_FLOOR
        met.append(ok)
        statement = f"OHPL-aug reaches the moving {obj} in at least {AUG_MOVING_FLOOR:g} % of runs"
        rows.append(_aug_row(f"h {obj}", statement, f"OHPL-aug moving success on the {obj} (%)", cell,
                             int(g["seed"].nunique()), ok))
    everything = {**NOT_MEASURED, "units": len(met)}
    rows.append(_pre_row("h", f"OHPL-aug reaches every moving object in at least {AUG_MOVING_FLOOR:g} % of runs",
                         f"objects meeting (h), of {len(met)}: {sum(met)}", everything,
                         bool(met) and all(met), "per-object rows above"))
    static, full = _agents(runs, {**aug, **STATIC}), _agents(runs, {**OHPL, **STATIC, "arch": "full"})
    if static is not None and full is None:  # OHPL-aug's run read without the paper run beside it
        rows.append(_pre_row("i", "OHPL-aug's static success is no lower than OHPL-full's",
                             "static success, OHPL-aug - OHPL-full, unpaired (other seeds) (pp)", NOT_MEASURED,
                             False,
                             "not measured: no OHPL-full static runs (read the paper run beside this one)"))
    elif static is not None:
        diff = stats.unpaired_difference((static["k"], static["n"]), (full["k"], full["n"]), resamples, seed)
        ours = {"ours": 100 * diff["mean"], "low": 100 * diff["low"], "high": 100 * diff["high"],
                "units": diff["agents"][0], "seeds": int(static["seed"].nunique()), "unpaired": diff["agents"][1]}
        rows.append(_pre_row("i", "OHPL-aug's static success is no lower than OHPL-full's",
                             "static success, OHPL-aug - OHPL-full, unpaired (other seeds) (pp)", ours,
                             diff["mean"] >= 0, f"unpaired: {diff['agents'][0]} OHPL-aug agents against "
                                                f"{diff['agents'][1]} OHPL-full agents"))
    return rows


def _aug_row(claim, statement, contrast, cell: dict, seeds: int, ok: bool) -> dict:
    ours = {"ours": 100 * cell["mean"], "low": 100 * cell["low"], "high": 100 * cell["high"],
            "units": cell["agents"], "seeds": seeds, "unpaired": 0}
    return _pre_row(claim, statement, contrast, ours, ok, stats.interval_flag(cell["agents"], seeds))


def _pre_row(claim, statement, contrast, ours: dict, ok: bool, flag: str) -> dict:
    return {"claim": claim, "statement": statement, "source": PREREGISTRATION, "contrast": contrast,
            "paper": "— (beyond the paper)", **ours,
            "verdict": ("met" if ok else "not met") if ours["units"] else "not measured",
            "kind": "pre-registered", "flag": flag, "verdict_objects": "— (criteria as registered)"}


def claims_note(resamples: int = stats.RESAMPLES) -> str:
    """The table's note: how the intervals are made and the rule of each kind."""
    rules = "\n".join(f"- {k}: {r}" for k, r in RULES.items())
    return (f"Intervals: two-level percentile bootstrap ({resamples} resamples, fixed seed) over agents or "
            "pairs of agents, then each one's runs (ohpl.analysis.stats). The paper's numbers are means over Table I's "
            "starts or Table II's objects, differences in percentage points. Pairs are formed only for seeds "
            "both sides have. A claim whose runs the study lacks is not measured.\n\nVerdict rules:\n" + rules + "\n")


def write_claims(table: pd.DataFrame, out_dir, name: str = "claims", resamples: int = stats.RESAMPLES,
                 preset: str = "paper") -> list[Path]:
    """``<out_dir>/<name>.csv`` and ``<name>.md`` (atomic): the Markdown says what each column is
    above the table, quotes each claim and gives the note under it; a preset other than "paper"
    is labelled a smoke run, whose verdicts test the pipeline, not the paper."""
    out_dir = Path(out_dir)
    csv = atomic_write(out_dir / f"{name}.csv", lambda tmp: table.to_csv(tmp, index=False, float_format="%.3f"))
    shown = table.drop(columns=["statement"]).copy()
    for c in ("ours", "low", "high"):
        shown[c] = shown[c].map(lambda v: "—" if pd.isna(v) else f"{v:+.2f}" if abs(v) >= 0.1 else f"{v:.3f}")
    columns = "\n".join(f"- `{c}`: {d}" for c, d in COLUMNS.items())
    smoke = stamp_text(preset, [])[1]
    banner = f"**{smoke}: these verdicts test the pipeline, not the paper.**\n\n" if smoke else ""
    text = (f"# The paper's claims over agents\n\n{banner}Columns:\n{columns}\n\n" + markdown_table(shown) + "\n"
            + "\n".join(f"- ({r.claim}) \"{r.statement}\"" for r in table.itertuples()) + "\n\n"
            + claims_note(resamples))
    return [csv, write_text(out_dir / f"{name}.md", text)]
