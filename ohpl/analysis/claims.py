"""The paper's claims against the study's agents: a table computed from the runs, never typed.

Each claim is a paired contrast over agents (``ohpl.analysis.stats``) or a measured quantity, beside the
number the paper's Tables I and II or its text give (``ohpl.analysis.paper``), with a verdict by the rule
of its kind (``RULES``). ``load_reach_runs`` reads the reach runs of one or more run folders.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from ohpl.analysis import stats
from ohpl.analysis.paper import BOTTOM, MIDDLE_TOP, PAPER_SHARE, PAPER_STEPS, PAPER_TABLE1, PAPER_TABLE2
from ohpl.analysis.report import markdown_table, stamp_text
from ohpl.provenance.layout import REACH_TASKS, parse_run_name, parse_spread_name
from ohpl.provenance.manifest import atomic_write, write_text
from ohpl.proxy.augment import AUG_ARCH

COMPETITIVE_MARGIN = 10.0  # percentage points: "competitive" = at most this far below Scratch
SHARE_FACTOR = 2.0  # "about X %": within a factor of this of X
PROXY_STEPS = "mean_steps_to_J>0.8"

RULES = {
    "difference": "supported when the paired 95 % interval excludes 0 in the paper's direction, "
                  "contradicted when it excludes 0 in the other, otherwise not supported",
    "competitive": f"non-inferiority with a {COMPETITIVE_MARGIN:g} pp margin: supported when the interval's "
                   f"low end is above -{COMPETITIVE_MARGIN:g} pp, contradicted when its high end is below it, "
                   "otherwise not supported",
    "share": f"a parameter count has no sampling error: supported when within a factor {SHARE_FACTOR:g} of the "
             "paper's share, otherwise contradicted",
    "band": "supported when the 95 % interval over agents lies inside the paper's range, contradicted when "
            "it lies wholly outside, otherwise not supported",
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
}


# -- loading ---------------------------------------------------------------------------------------------

NOT_MEASURED = {"ours": np.nan, "low": np.nan, "high": np.nan, "units": 0, "seeds": 0, "unpaired": 0}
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

def _paper_mean(table, models, keys) -> float:
    return float(np.mean([table[m][k][0] for m in models for k in keys]))


def paper_sides() -> dict:
    """Each claim's two sides from the paper's Tables I and II (means of success %): the claim's
    number is the first minus the second, in percentage points."""
    ohpl = [("OHPL", "base"), ("OHPL", "full")]
    scratch = [("Scratch", "base"), ("Scratch", "full")]
    starts, objects = MIDDLE_TOP + BOTTOM, list(PAPER_TABLE2[ohpl[0]])
    t1 = lambda models, keys=starts: _paper_mean(PAPER_TABLE1, models, keys)  # noqa: E731
    t2 = lambda models: _paper_mean(PAPER_TABLE2, models, objects)  # noqa: E731
    full, base = [ohpl[1]], [ohpl[0]]
    return {
        "a": (t1(full), t1(base)),
        "a'": (t1(full, BOTTOM) - t1(base, BOTTOM), t1(full, MIDDLE_TOP) - t1(base, MIDDLE_TOP)),
        "b": (t2(full), t2(base)),
        "c": (t2(ohpl), t2(scratch)),
        "d": (t1(scratch), t2(scratch)),
        "e": (t1(ohpl, MIDDLE_TOP), t1(ohpl, BOTTOM)),
    }


def paper_numbers() -> dict:
    """Each claim's number from the paper's tables (pp)."""
    return {claim: first - second for claim, (first, second) in paper_sides().items()}


# -- claims ------------------------------------------------------------------------------------------------

PAPER_ARCHS = {"arch": ("base", "full")}  # the paper's claims are about its two archs, never OHPL-aug
OHPL, STATIC, MOVING = {"method": "ohpl", **PAPER_ARCHS}, {"task": "static"}, {"task": "moving"}
PAIR_ARCH = ("object", "arch", "seed")
CONTRASTS = [
    ("a", "OHPL-full, with the additional dynamic filter, records better success rates than OHPL-base on average",
     "Sec. IV-C, Table I", "OHPL static success, full - base (pp)", "difference", stats.PAIR_ON,
     [(1, {**OHPL, **STATIC, "arch": "full"}), (-1, {**OHPL, **STATIC, "arch": "base"})]),
    ("a'", "... by achieving better performance in bottom cases",
     "Sec. IV-C, Table I", "OHPL static full - base at B/BL/BR minus at the middle and top starts (pp)",
     "difference", stats.PAIR_ON,
     [(1, {**OHPL, **STATIC, "arch": "full", "start": BOTTOM}),
      (-1, {**OHPL, **STATIC, "arch": "base", "start": BOTTOM}),
            (-1, {**OHPL, **STATIC, "arch": "full", "start": MIDDLE_TOP}),
            (1, {**OHPL, **STATIC, "arch": "base", "start": MIDDLE_TOP})]),
    ("b", "the network has better generalisation when the agent is deployed to perform static and moving "
          "object reaching task", "Sec. V, Table II", "OHPL moving success, full - base (pp)", "difference",
     stats.PAIR_ON, [(1, {**OHPL, **MOVING, "arch": "full"}), (-1, {**OHPL, **MOVING, "arch": "base"})]),
    ("c", "OHPL agents ... generally show good performance and are competitive to the Scratch agents",
     "Sec. IV-C, Table II", "moving success, OHPL - Scratch, both archs, paired by object, arch, seed (pp)",
     "competitive", PAIR_ARCH, [(1, {**MOVING, **OHPL}), (-1, {**MOVING, "method": "scratch"})]),
    ("d", "Scratch models show significant performance decrease when they are deployed to the moving object "
          "reaching task", "Sec. IV-C, Tables I-II",
     "Scratch success, static - moving, both archs, paired by object, arch, seed (pp)",
     "difference", PAIR_ARCH, [(1, {**STATIC, "method": "scratch"}), (-1, {**MOVING, "method": "scratch"})]),
    ("e", "The OHPL agents ... show good results when the initial position is top ... or middle ..., while "
          "showing low success rates in bottom cases", "Sec. IV-C, Table I",
     "OHPL static success, middle and top starts - bottom starts, both archs, paired by object, arch, seed (pp)",
     "difference", PAIR_ARCH,
     [(1, {**OHPL, **STATIC, "start": MIDDLE_TOP}), (-1, {**OHPL, **STATIC, "start": BOTTOM})]),
]


def verdict(kind: str, low: float, high: float, paper: float | tuple) -> str:
    """The verdict of ``RULES[kind]`` for our interval [low, high] against the paper's number or range."""
    if kind == "difference":
        sign = 1.0 if paper >= 0 else -1.0
        lo, hi = sorted((sign * low, sign * high))
        return "supported" if lo > 0 else "contradicted" if hi < 0 else "not supported"
    if kind == "competitive":
        return ("supported" if low > -COMPETITIVE_MARGIN else "contradicted" if high < -COMPETITIVE_MARGIN
                else "not supported")
    if kind == "share":
        return "supported" if paper / SHARE_FACTOR <= low and high <= paper * SHARE_FACTOR else "contradicted"
    lo_p, hi_p = paper
    return "supported" if lo_p <= low and high <= hi_p else "contradicted" if high < lo_p or low > hi_p \
        else "not supported"


def _row(claim, statement, source, contrast, kind, paper, paper_text, ours: dict, flag: str) -> dict:
    result = verdict(kind, ours["low"], ours["high"], paper) if ours["units"] else "not measured"
    return {"claim": claim, "statement": statement, "source": source, "contrast": contrast, "paper": paper_text,
            **{k: ours[k] for k in ("ours", "low", "high", "units", "seeds", "unpaired")},
            "verdict": result, "kind": kind, "flag": flag}


def _contrast_row(runs, spec, sides, resamples, seed):
    claim, statement, source, contrast, kind, pair_on, terms = spec
    paper = sides[0] - sides[1]
    text = f"{paper:+.1f} = {sides[0]:.1f} - {sides[1]:.1f}" if claim != "a'" else \
        f"{paper:+.1f} = ({sides[0]:+.1f}) - ({sides[1]:+.1f})"
    absent = [where for _, where in terms if not stats.selects(runs, where)]
    if absent:  # a claim whose runs the study lacks is reported as not measured
        return _row(claim, statement, source, contrast, kind, paper, text, NOT_MEASURED,
                    f"not measured: no runs with {absent[0]}")
    res = stats.paired_contrast(runs, terms, pair_on=pair_on, resamples=resamples, seed=seed).iloc[0]
    ours = {"ours": 100 * res["mean"], "low": 100 * res["low"], "high": 100 * res["high"],
            "units": int(res["pairs"]), "seeds": int(res["seeds"]), "unpaired": int(res["unpaired"])}
    return _row(claim, statement, source, contrast, kind, paper, text, ours, res["flag"])


def _share_row(share_pct: float):
    ours = {"ours": share_pct, "low": share_pct, "high": share_pct, "units": 1, "seeds": 0, "unpaired": 0}
    return _row("f", "the dynamic filter makes 0.01% parameter increase to the total number of parameters",
                "Sec. IV-B, Sec. V", "dynamic filter's share of the full network's parameters (%)", "share",
                PAPER_SHARE, f"{PAPER_SHARE:g}", ours, "exact count")


def _steps_row(proxy: pd.DataFrame, column: str, resamples: int, seed: int):
    if column not in proxy.columns:
        raise ValueError(f"the proxy table lacks column {column!r}")
    steps = proxy[column].dropna().to_numpy(dtype=float)
    statement, source = "the localisation can be achieved in 7-15 steps", "Sec. III-D, IV-A"
    contrast, band = f"proxy agents' mean steps to success ({column})", f"{PAPER_STEPS[0]:g}-{PAPER_STEPS[1]:g}"
    if steps.size == 0:  # no agent ever succeeded on the proxy (e.g. a smoke run), or only OHPL-aug's
        why = "no proxy agent succeeded" if len(proxy) else "no OHPL base or full proxy agents"
        return _row("g", statement, source, contrast, "band", PAPER_STEPS, band, NOT_MEASURED,
                    f"not measured: {why}")
    rng = np.random.default_rng(seed)
    boot = steps[rng.integers(steps.size, size=(resamples, steps.size))].mean(axis=1)
    low, high = np.quantile(boot, [(1 - stats.LEVEL) / 2, (1 + stats.LEVEL) / 2])
    seeds = int(proxy["seed"].nunique()) if "seed" in proxy.columns else 1
    ours = {"ours": float(steps.mean()), "low": float(low), "high": float(high), "units": int(steps.size),
            "seeds": seeds, "unpaired": 0}
    flag = "agents' mean steps resampled over agents (one level)" + ("; one seed" if seeds == 1 else "")
    return _row("g", statement, source, contrast, "band", PAPER_STEPS, band, ours, flag)


def claims_table(runs: pd.DataFrame, proxy: pd.DataFrame | None = None, filter_share: float | None = None,
                 steps_column: str = PROXY_STEPS, resamples: int = stats.RESAMPLES, seed: int = 0) -> pd.DataFrame:
    """One row per claim (columns: ``COLUMNS``). ``runs``: reach runs of both tasks (``load_reach_runs``);
    ``proxy``: one row per proxy agent with ``steps_column``; ``filter_share``: the filter's share of
    the full network's parameters (a fraction), measured from ``ohpl.proxy.network`` when not given."""
    if filter_share is None:
        from ohpl.proxy.network import QNetwork, parameter_counts  # deferred: PyTorch

        filter_share = parameter_counts(QNetwork("full"))["filter_share"]
    sides = paper_sides()
    rows = [_contrast_row(runs, spec, sides[spec[0]], resamples, seed) for spec in CONTRASTS]
    rows.append(_share_row(100 * filter_share))
    if proxy is not None:  # the paper's claim, of OHPL base and full: OHPL-aug's agents have rows of their own
        paper_archs = proxy[proxy["arch"] != AUG_ARCH] if "arch" in proxy.columns else proxy
        rows.append(_steps_row(paper_archs, steps_column, resamples, seed))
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
            "kind": "pre-registered", "flag": flag}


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
