"""Statistics over agents: the unit of evidence is an agent (object, method, arch, seed), not a run.

Input: a runs frame, one row an episode, with ``success`` (0/1) and the agent's columns among
``task, method, arch, object, seed`` (whichever are present identify the agent).

- A cell's number is the mean over its agents of each agent's success ratio. Its interval is a
  two-level percentile bootstrap: resample the cell's agents with replacement, then each resampled
  agent's runs with replacement (for 0/1 outcomes, ``n`` runs drawn from an agent with ``k``
  successes have exactly a Binomial(n, k/n) success count, which is how they are drawn).
  ``RESAMPLES`` resamples, a fresh ``numpy.random.default_rng(seed)`` per cell, so a table is the
  same whatever order or subset of cells is computed.
- The interquartile mean (IQM) is the mean of the middle 50 % of agent scores with fractional
  weights at the quartiles: ``2 * integral of the empirical quantile function over [0.25, 0.75]``.
  For a count that is a multiple of 4 it equals rliable's ``scipy.stats.trim_mean(x, 0.25)``;
  otherwise that drops ``floor(n / 4)`` scores from each end whole, and this weights the two
  boundary scores by the share of them inside the quartiles.
- The binomial SE over runs, ``sqrt(p (1 - p) / n)`` of the pooled runs (``ohpl.proxy.task``), is the
  paper's; it treats runs of one agent as independent and stands beside, never instead of, the
  interval.
- Paired contrasts pair agents by ``pair_on`` (default object and seed): only units present in every
  term are paired, the others are counted in ``unpaired`` and left out.
- A difference between methods whose seeds mean nothing across them (OHPL and Scratch) is not
  paired: ``stratified_difference`` compares every agent of one side with every agent of the
  other within strata (object and arch) and averages the strata.
- Every interval above conditions on the objects. With ``objects=True`` the objects are resampled
  too, as a third level above the agents (or pairs): each resample draws the objects with
  replacement, and for each drawn object its own agents and runs afresh. The number is then a
  mean over objects, equal to the mean over agents when every object has as many.
"""

from __future__ import annotations

import math
import numpy as np
import pandas as pd

from ohpl.proxy.task import standard_error

AGENT_KEYS = ("task", "method", "arch", "object", "seed")
RESAMPLES = 10_000
LEVEL = 0.95
PAIR_ON = ("object", "seed")


# -- point estimates -----------------------------------------------------------------------------------

def iqm_weights(n: int) -> np.ndarray:
    """Weights of the sorted scores in the interquartile mean of ``n`` scores (they sum to 1)."""
    if n < 1:
        raise ValueError(f"the interquartile mean needs at least one score, got {n}")
    edges = np.arange(n + 1) / n
    overlap = np.clip(np.minimum(edges[1:], 0.75) - np.maximum(edges[:-1], 0.25), 0.0, None)
    return 2.0 * overlap


def interquartile_mean(scores) -> float:
    """Mean of the middle 50 % of ``scores``, boundary scores weighted by their share inside it;
    summed exactly (``math.fsum``), so that a table's rounding does not depend on the CPU's BLAS."""
    x = np.sort(np.asarray(scores, dtype=float).ravel())
    return math.fsum(x * iqm_weights(x.size))


# -- validation and per-agent scores ----------------------------------------------------------------

def _check(runs: pd.DataFrame, columns) -> None:
    if len(runs) == 0:
        raise ValueError("the runs frame is empty")
    missing = [c for c in ("success", *columns) if c not in runs.columns]
    if missing:
        raise ValueError(f"the runs frame lacks column(s) {', '.join(missing)}")
    bad = ~runs["success"].isin([0, 1])
    if bad.any():
        raise ValueError(f"success must be 0 or 1, got {runs['success'][bad].iloc[0]!r}")


def agent_keys(runs: pd.DataFrame, exclude=()) -> list[str]:
    """The columns of ``AGENT_KEYS`` present in ``runs``, less ``exclude``."""
    return [c for c in AGENT_KEYS if c in runs.columns and c not in exclude]


def agent_scores(runs: pd.DataFrame, by=()) -> pd.DataFrame:
    """One row per agent (and ``by`` group): successes ``k``, runs ``n``, ``score = k / n``."""
    by = list(by)
    _check(runs, by)
    keys = by + agent_keys(runs, by)
    g = runs.groupby(keys, sort=False)["success"].agg(k="sum", n="count").reset_index()
    g["score"] = g["k"] / g["n"]
    return g


def _interval(samples: np.ndarray, level: float) -> tuple[float, float]:
    a = (1.0 - level) / 2.0
    lo, hi = np.round(np.quantile(samples, [a, 1.0 - a]), 12)  # sums of ratios: no 1e-17 "above zero"
    return float(lo), float(hi)


def _resample(k: np.ndarray, n: np.ndarray, idx: np.ndarray, rng) -> np.ndarray:
    """Success ratios of resampled agents ``idx`` after resampling each one's runs."""
    return rng.binomial(n[idx], k[idx] / n[idx]) / n[idx]


def interval_flag(units: int, seeds: int, unit: str = "agent") -> str:
    if units == 1:
        return f"one {unit}: the interval is over runs only"
    if seeds == 1:
        return "one seed: the interval is over objects and runs, not seeds"
    return ""


# -- cells -------------------------------------------------------------------------------------------------

def bootstrap_cell(k, n, resamples: int = RESAMPLES, seed: int = 0, level: float = LEVEL) -> dict:
    """Mean and IQM over agents with ``k`` successes of ``n`` runs each, and their intervals."""
    k, n = np.asarray(k, dtype=np.int64), np.asarray(n, dtype=np.int64)
    if k.size == 0 or k.shape != n.shape or (n < 1).any() or (k < 0).any() or (k > n).any():
        raise ValueError("bootstrap_cell needs agents with 0 <= k <= n and n >= 1")
    if resamples < 1:
        raise ValueError(f"resamples must be at least 1, got {resamples}")
    rng = np.random.default_rng(seed)
    p = _resample(k, n, rng.integers(k.size, size=(resamples, k.size)), rng)
    scores = k / n
    mean_lo, mean_hi = _interval(p.mean(axis=1), level)
    iqm_lo, iqm_hi = _interval((np.sort(p, axis=1) * iqm_weights(k.size)).sum(axis=1), level)  # numpy sums: no BLAS
    pooled = float(k.sum() / n.sum())
    return {"agents": int(k.size), "runs": int(n.sum()), "mean": float(scores.mean()), "low": mean_lo,
            "high": mean_hi, "iqm": interquartile_mean(scores), "iqm_low": iqm_lo, "iqm_high": iqm_hi,
            "pooled": pooled, "binomial_se": standard_error(pooled, int(n.sum()))}


def cell_stats(runs: pd.DataFrame, by, resamples: int = RESAMPLES, seed: int = 0,
               level: float = LEVEL) -> pd.DataFrame:
    """Per ``by`` cell: agents, seeds, runs, mean over agents with its interval (low, high), IQM
    with its interval, the pooled success over runs and its binomial SE (paper style), and a flag
    for cells of one agent or one seed."""
    by = list(by)
    scores = agent_scores(runs, by)
    rows = []
    for key, g in (scores.groupby(by, sort=False) if by else [((), scores)]):
        stats = bootstrap_cell(g["k"].to_numpy(), g["n"].to_numpy(), resamples, seed, level)
        seeds = int(g["seed"].nunique()) if "seed" in g else 1
        rows.append({**dict(zip(by, key)), "seeds": seeds, **stats, "flag": interval_flag(stats["agents"], seeds)})
    return pd.DataFrame(rows)


def unpaired_difference(a, b, resamples: int = RESAMPLES, seed: int = 0, level: float = LEVEL) -> dict:
    """Mean over ``a``'s agents minus mean over ``b``'s (each ``(k, n)`` arrays of successes and runs),
    for two groups with no agent in common (other seeds): both resampled on their own, two-level."""
    (ka, na), (kb, nb) = ((np.asarray(k, dtype=np.int64), np.asarray(n, dtype=np.int64)) for k, n in (a, b))
    for k, n in ((ka, na), (kb, nb)):
        if k.size == 0 or k.shape != n.shape or (n < 1).any() or (k < 0).any() or (k > n).any():
            raise ValueError("unpaired_difference needs agents with 0 <= k <= n and n >= 1 on both sides")
    rng = np.random.default_rng(seed)
    boot = [_resample(k, n, rng.integers(k.size, size=(resamples, k.size)), rng).mean(axis=1)
            for k, n in ((ka, na), (kb, nb))]
    low, high = _interval(boot[0] - boot[1], level)
    return {"mean": round(float((ka / na).mean() - (kb / nb).mean()), 12), "low": low, "high": high,
            "agents": (int(ka.size), int(kb.size))}


# -- paired contrasts ----------------------------------------------------------------------------------

def select(runs: pd.DataFrame, where: dict) -> pd.Series:
    mask = pd.Series(True, index=runs.index)
    for col, val in where.items():
        if col not in runs.columns:
            raise ValueError(f"the runs frame lacks column {col!r} used in a contrast")
        vals = list(val) if isinstance(val, (list, tuple, set, frozenset)) else [val]
        mask &= runs[col].isin(vals)
    return mask


def selects(runs: pd.DataFrame, where: dict) -> bool:
    """Whether any run matches ``where`` (``{column: value or values}``; a missing column matches none)."""
    return all(c in runs.columns for c in where) and bool(select(runs, where).any())


def pair_scores(runs: pd.DataFrame, terms, pair_on=PAIR_ON, by=()) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per pair unit (``by`` + ``pair_on``): each term's ``k<i>``, ``n<i>``, and the contrast
    ``diff = sum_i weight_i * k<i> / n<i>``; ``terms`` is a sequence of ``(weight, {column: value
    or values})``. Returns (paired units, unpaired units with the terms they lack).

    Each term of a unit must select the runs of one agent: a term that pools agents is refused."""
    by, pair_on = list(by), list(pair_on)
    _check(runs, by + pair_on)
    if not terms:
        raise ValueError("a contrast needs at least one term")
    keys = by + pair_on
    parts = []
    for i, (weight, where) in enumerate(terms):
        rows = runs[select(runs, where)]
        if len(rows) == 0:
            raise ValueError(f"contrast term {where} selects no runs")
        others = agent_keys(rows, keys)
        pooled = rows.groupby(keys, sort=False)[others].nunique().gt(1).any(axis=1) if others else None
        if pooled is not None and pooled.any():
            unit = dict(zip(keys, np.atleast_1d(pooled[pooled].index[0])))
            raise ValueError(f"contrast term {where} pools several agents for {unit}: "
                             f"fix {', '.join(others)} in the term, by or pair_on")
        parts.append(rows.groupby(keys, sort=False)["success"].agg(**{f"k{i}": "sum", f"n{i}": "count"}))
    table = pd.concat(parts, axis=1, join="outer")
    have = table[[f"n{i}" for i in range(len(terms))]].notna()
    unpaired = table.loc[~have.all(axis=1)].reset_index()[keys]
    unpaired["missing"] = [", ".join(str(terms[i][1]) for i in range(len(terms)) if not h[i])
                           for h in have[~have.all(axis=1)].to_numpy()]
    paired = table.loc[have.all(axis=1)].astype(np.int64).reset_index()
    paired["diff"] = sum(w * paired[f"k{i}"] / paired[f"n{i}"] for i, (w, _) in enumerate(terms))
    return paired, unpaired


def _contrast_draws(paired: pd.DataFrame, weights, draws: int, rng) -> np.ndarray:
    """``draws`` resampled mean contrasts over ``paired``'s units (units, then runs in every term)."""
    idx = rng.integers(len(paired), size=(draws, len(paired)))
    boot = sum(w * _resample(paired[f"k{i}"].to_numpy(), paired[f"n{i}"].to_numpy(), idx, rng)
               for i, w in enumerate(weights))
    return boot.mean(axis=1)


def _over_objects(frame: pd.DataFrame, draw_object, resamples: int, rng) -> np.ndarray:
    """The objects as a third level: ``resamples`` means over objects drawn with replacement, each
    drawn object's number resampled afresh by ``draw_object(rows_of_the_object, draws, rng)``."""
    if "object" not in frame.columns:
        raise ValueError("resampling objects needs an object column")
    groups = [g for _, g in frame.groupby("object", sort=True)]
    m = len(groups)
    inner = np.stack([draw_object(g, m * resamples, rng).reshape(m, resamples) for g in groups])  # object, slot, resample
    picked = rng.integers(m, size=(resamples, m))
    return inner[picked, np.arange(m)[None, :], np.arange(resamples)[:, None]].mean(axis=1)


def bootstrap_contrast(paired: pd.DataFrame, weights, resamples: int = RESAMPLES, seed: int = 0,
                       level: float = LEVEL, objects: bool = False) -> dict:
    """Mean contrast over paired units (from ``pair_scores``) and its two-level bootstrap interval:
    resample units, then each unit's runs within every term; ``objects``: objects first (three levels)."""
    if len(paired) == 0:
        raise ValueError("no unit has runs in every term of the contrast")
    if resamples < 1:
        raise ValueError(f"resamples must be at least 1, got {resamples}")
    rng = np.random.default_rng(seed)
    if objects:
        boot = _over_objects(paired, lambda g, draws, r: _contrast_draws(g, weights, draws, r), resamples, rng)
    else:
        boot = _contrast_draws(paired, weights, resamples, rng)
    low, high = _interval(boot, level)
    return {"pairs": len(paired), "mean": round(float(paired["diff"].mean()), 12), "low": low, "high": high}


def mean_interval(values, objects=None, resamples: int = RESAMPLES, seed: int = 0,
                  level: float = LEVEL) -> tuple[float, float]:
    """Interval of the mean of per-unit ``values`` (one number per agent or capture, no runs below
    them): the units resampled, or with ``objects`` (each unit's object) the objects, then their units."""
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        raise ValueError("mean_interval needs at least one value")
    rng = np.random.default_rng(seed)
    if objects is None:
        return _interval(x[rng.integers(x.size, size=(resamples, x.size))].mean(axis=1), level)
    frame = pd.DataFrame({"object": objects, "x": x})

    def draw_object(g, draws, r):
        v = g["x"].to_numpy()
        return v[r.integers(v.size, size=(draws, v.size))].mean(axis=1)
    return _interval(_over_objects(frame, draw_object, resamples, rng), level)


def _sides_draws(a: pd.DataFrame, b: pd.DataFrame, draws: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """Each side's agents resampled ``draws`` times, then each one's runs: (draws, agents) ratios."""
    return tuple(_resample(g["k"].to_numpy(), g["n"].to_numpy(), rng.integers(len(g), size=(draws, len(g))), rng)
                 for g in (a, b))


def _stratum_draws(a: pd.DataFrame, b: pd.DataFrame, draws: int, rng) -> np.ndarray:
    """Resampled (mean over ``a``'s agents) - (mean over ``b``'s), two-level on each side."""
    ra, rb = _sides_draws(a, b, draws, rng)
    return ra.mean(axis=1) - rb.mean(axis=1)


def _strata_cells(a: pd.DataFrame, b: pd.DataFrame, strata: list, resamples: int) -> tuple[list, list, int]:
    """The strata both sides have (sorted), each one's (a rows, b rows), and how many strata only
    one side has; refuses sides with none in common."""
    if resamples < 1:
        raise ValueError(f"resamples must be at least 1, got {resamples}")
    keys = [set(map(tuple, g[strata].to_numpy())) for g in (a, b)]
    common = sorted(keys[0] & keys[1])
    if not common:
        raise ValueError(f"the two sides share no stratum of {', '.join(strata)}")
    cells = [tuple(g[(g[strata] == pd.Series(key, index=strata)).all(axis=1)] for g in (a, b)) for key in common]
    return common, cells, len(keys[0] ^ keys[1])


def stratified_difference(a: pd.DataFrame, b: pd.DataFrame, strata=("object", "arch"), resamples: int = RESAMPLES,
                          seed: int = 0, level: float = LEVEL, objects: bool = False) -> dict:
    """Mean over strata of (mean over ``a``'s agents - mean over ``b``'s), for two sets of agents
    (``agent_scores`` frames with ``k``, ``n`` and the ``strata`` columns) that share no agent and
    whose seeds are not comparable: every agent of one side against every agent of the other in
    its stratum. Strata that only one side has are counted in ``unmatched`` and left out. Each side
    of a stratum is resampled on its own (agents, then runs); ``objects``: objects first."""
    strata = list(strata)
    common, cells, unmatched = _strata_cells(a, b, strata, resamples)
    point = float(np.mean([ga["score"].mean() - gb["score"].mean() for ga, gb in cells]))
    rng = np.random.default_rng(seed)
    if objects:
        frame = pd.DataFrame({"object": [dict(zip(strata, key))["object"] for key in common], "cell": range(len(common))})

        def draw_object(g, draws, r):
            return np.mean([_stratum_draws(*cells[c], draws, r) for c in g["cell"]], axis=0)
        boot = _over_objects(frame, draw_object, resamples, rng)
    else:
        boot = np.mean([_stratum_draws(ga, gb, resamples, rng) for ga, gb in cells], axis=0)
    low, high = _interval(boot, level)
    return {"mean": round(point, 12), "low": low, "high": high, "strata": len(common),
            "agents": (int(sum(len(ga) for ga, _ in cells)), int(sum(len(gb) for _, gb in cells))),
            "unmatched": unmatched}


def paired_contrast(runs: pd.DataFrame, terms, pair_on=PAIR_ON, by=(), resamples: int = RESAMPLES,
                    seed: int = 0, level: float = LEVEL) -> pd.DataFrame:
    """Per ``by`` group: pairs, unpaired units left out, seeds, the mean contrast over pairs and its
    interval, and a flag for one pair or one seed."""
    by = list(by)
    paired, unpaired = pair_scores(runs, terms, pair_on, by)
    weights = [w for w, _ in terms]
    keys = list(dict.fromkeys(map(tuple, pd.concat([paired[by], unpaired[by]]).to_numpy()))) if by else [()]
    rows = []
    for key in keys:
        g, lost = paired, unpaired
        for col, val in zip(by, key):
            g, lost = g[g[col] == val], lost[lost[col] == val]
        if len(g):
            stats = bootstrap_contrast(g, weights, resamples, seed, level)
        else:  # every unit of the group lacks a partner
            stats = {"pairs": 0, "mean": np.nan, "low": np.nan, "high": np.nan}
        seeds = int(g["seed"].nunique()) if "seed" in g else 1
        flag = interval_flag(stats["pairs"], seeds, "pair") if len(g) else "no pair: nothing to compare"
        rows.append({**dict(zip(by, key)), **stats, "unpaired": len(lost), "seeds": seeds, "flag": flag})
    return pd.DataFrame(rows)


def paired_difference(runs: pd.DataFrame, factor: str, a, b, pair_on=PAIR_ON, by=(), **kw) -> pd.DataFrame:
    """``factor == a`` minus ``factor == b``, paired by ``pair_on`` within each ``by`` group."""
    return paired_contrast(runs, [(1.0, {factor: a}), (-1.0, {factor: b})], pair_on, by, **kw)


def differences(runs: pd.DataFrame, **kw) -> pd.DataFrame:
    """The study's three paired differences, one frame with a ``contrast`` column:
    OHPL full minus base per task; OHPL minus Scratch per task and arch; static minus moving per
    method and arch (where ``runs`` has the columns and levels each needs), paired by object and
    seed. A seed that only one side has is left out of that pair (``unpaired``)."""
    out = []
    has = {c: set(runs[c]) if c in runs.columns else set() for c in ("method", "arch", "task")}
    if {"full", "base"} <= has["arch"] and "ohpl" in has["method"]:
        by = [c for c in ("task",) if c in runs.columns]
        out.append(paired_difference(runs[runs["method"] == "ohpl"], "arch", "full", "base", by=by, **kw)
                   .assign(contrast="OHPL full - base"))
    if {"ohpl", "scratch"} <= has["method"]:
        by = [c for c in ("task", "arch") if c in runs.columns]
        out.append(paired_difference(runs, "method", "ohpl", "scratch", by=by, **kw)
                   .assign(contrast="OHPL - Scratch"))
    if {"static", "moving"} <= has["task"]:
        by = [c for c in ("method", "arch") if c in runs.columns]
        out.append(paired_difference(runs, "task", "static", "moving", by=by, **kw)
                   .assign(contrast="static - moving"))
    if not out:
        raise ValueError("the runs frame has none of the levels a paired difference needs")
    frame = pd.concat(out, ignore_index=True)
    first = ["contrast"] + [c for c in ("task", "method", "arch") if c in frame.columns]
    return frame[first + [c for c in frame.columns if c not in first]]


# -- the field's summaries (rliable: Agarwal et al. 2021) ------------------------------------------

def _beats(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + P(X = Y) / 2 between the last axes' samples (the Mann-Whitney U over their sizes)."""
    gt = (x[..., :, None] > y[..., None, :]).mean(axis=(-2, -1))
    eq = (x[..., :, None] == y[..., None, :]).mean(axis=(-2, -1))
    return gt + eq / 2


def probability_of_improvement(a: pd.DataFrame, b: pd.DataFrame, strata=("object",), resamples: int = RESAMPLES,
                               seed: int = 0, level: float = LEVEL) -> dict:
    """P(X > Y): the chance that an agent of ``a`` scores above an agent of ``b`` of the same
    stratum (ties count half), averaged over the strata both have, as rliable computes it over
    tasks; its interval resamples each side's agents and runs within every stratum. ``a`` and
    ``b``: ``agent_scores`` frames with the ``strata`` columns."""
    common, cells, _ = _strata_cells(a, b, list(strata), resamples)
    point = float(np.mean([_beats(ga["score"].to_numpy(), gb["score"].to_numpy()) for ga, gb in cells]))
    rng = np.random.default_rng(seed)
    boot = np.mean([_beats(*_sides_draws(ga, gb, resamples, rng)) for ga, gb in cells], axis=0)
    low, high = _interval(boot, level)
    return {"p": round(point, 12), "low": low, "high": high, "strata": len(common)}


def performance_profile(scores, thresholds, resamples: int = RESAMPLES, seed: int = 0,
                        level: float = LEVEL) -> pd.DataFrame:
    """The fraction of agents scoring above each threshold (rliable's performance profile over
    runs, here agents), with a bootstrap interval over agents; ``scores`` in [0, 1]."""
    x = np.asarray(scores, dtype=float)
    t = np.asarray(thresholds, dtype=float)
    if x.size == 0:
        raise ValueError("a performance profile needs at least one score")
    rng = np.random.default_rng(seed)
    boot = x[rng.integers(x.size, size=(resamples, x.size))]
    above = (boot[:, :, None] > t[None, None, :]).mean(axis=1)
    bounds = np.array([_interval(above[:, i], level) for i in range(t.size)]).reshape(-1, 2)
    return pd.DataFrame({"threshold": t, "fraction": (x[:, None] > t[None, :]).mean(axis=0),
                         "low": bounds[:, 0], "high": bounds[:, 1]})
