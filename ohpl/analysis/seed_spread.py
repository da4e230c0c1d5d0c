"""The seed spread of the OHPL agents: one row per agent and task (``summary``) and the pooled,
per-seed, paired, per-start and first-action figures that REPRODUCTION.md quotes (what ``ohpl
spread`` prints). Success here is pooled over runs: the sum of successes over the sum of runs."""

from __future__ import annotations

import pandas as pd

from ohpl.analysis.claims import load_reach_runs
from ohpl.analysis.paper import BOTTOM, TABLE2_OBJECTS

MODES = ("static", "moving")
ARCHS = ("base", "full")
FIRST_SEEDS = 2  # seeds 0 to this one: every object and arch has them
FIVE_SEEDS = ("mug", "cracker")  # OHPL-full's objects with seeds 0-4


def spread_runs(run_dirs) -> pd.DataFrame:
    """Every OHPL base and full reach run of the folders (``load_reach_runs``), its task as ``mode``."""
    runs = load_reach_runs(run_dirs)
    runs = runs[(runs["method"] == "ohpl") & runs["arch"].isin(ARCHS)]
    return runs.rename(columns={"task": "mode"}).reset_index(drop=True)


def summary(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per agent and mode, the paper's objects first: successes, runs, success % (one decimal)."""
    s = runs.groupby(["object", "arch", "seed", "mode"])["success"].agg(successes="sum", runs="size").reset_index()
    s["success_pct"] = (100 * s["successes"] / s["runs"]).round(1)
    present = list(dict.fromkeys(s["object"]))
    objects = [o for o in TABLE2_OBJECTS if o in present] + sorted(set(present) - set(TABLE2_OBJECTS))
    s["object"] = pd.Categorical(s["object"], objects, ordered=True)
    s["mode"] = pd.Categorical(s["mode"], MODES, ordered=True)
    s = s.sort_values(["object", "arch", "seed", "mode"]).reset_index(drop=True)
    s["object"], s["mode"] = s["object"].astype(str), s["mode"].astype(str)
    return s


def same_summary(committed: pd.DataFrame, fresh: pd.DataFrame) -> bool:
    """Whether two summaries hold the same cells, as their CSV text gives them."""
    return committed.shape == fresh.shape and bool((committed.astype(str).values == fresh.astype(str).values).all())


def _pct(cells: pd.DataFrame) -> str:
    return f"{100 * cells['successes'].sum() / cells['runs'].sum():.1f}"


def pooled_lines(s: pd.DataFrame) -> list[str]:
    """Pooled over objects and the first seeds, per mode and arch, and per seed."""
    first = s[s["seed"] <= FIRST_SEEDS]
    lines = [f"Pooled over the {first['object'].nunique()} objects and seeds 0-{FIRST_SEEDS} (success %; sum of "
             "successes / sum of runs):"]
    for mode in MODES:
        for arch in ARCHS:
            c = first[(first["mode"] == mode) & (first["arch"] == arch)]
            per_seed = " / ".join(_pct(g) for _, g in c.groupby("seed"))
            seeds = " / ".join(str(n) for n in sorted(set(c["seed"])))
            lines.append(f"  {mode:6s} {arch}: {_pct(c)}  (seeds {seeds}: {per_seed})")
    return lines


def paired_lines(s: pd.DataFrame) -> list[str]:
    """Full against base, paired by object and seed: how often each is ahead."""
    first = s[s["seed"] <= FIRST_SEEDS]
    pairs = first.pivot_table(index=["object", "seed"], columns=["mode", "arch"], values="successes")
    lines = [f"Paired by object and seed ({len(pairs)} pairs), full against base:"]
    for mode in MODES:
        full, base = pairs[mode, "full"], pairs[mode, "base"]
        lines.append(f"  {mode:6s}: full ahead {(full > base).sum()}, base ahead {(base > full).sum()}, "
                     f"tied {(full == base).sum()}")
    return lines


def per_object_lines(s: pd.DataFrame) -> list[str]:
    """Each object's success per seed and pooled, and the widest spread of one object and arch."""
    first = s[s["seed"] <= FIRST_SEEDS]
    objects = list(dict.fromkeys(first["object"]))
    lines = [f"Per object, seeds {' / '.join(map(str, range(FIRST_SEEDS + 1)))} and pooled (success %):"]
    for mode in MODES:
        for arch in ARCHS:
            cells = [first[(first["object"] == o) & (first["arch"] == arch) & (first["mode"] == mode)] for o in objects]
            lines.append(f"  {mode} {arch}: " + "; ".join(
                f"{o} {' / '.join(f'{v:g}' for v in c['success_pct'])} ({_pct(c)})" for o, c in zip(objects, cells)))
    for mode in MODES:
        spread = first[first["mode"] == mode].groupby(["object", "arch"])["success_pct"].agg(["min", "max"])
        widest = (spread["max"] - spread["min"]).idxmax()
        lines.append(f"Widest seed spread of one object and arch, {mode}: {' '.join(widest)}, "
                     f"{spread.loc[widest, 'min']:g} to {spread.loc[widest, 'max']:g} %")
    return lines


def five_seed_lines(s: pd.DataFrame) -> list[str]:
    """OHPL-full on the objects it has five seeds of: success per seed and pooled."""
    five = s[(s["arch"] == "full") & s["object"].isin(FIVE_SEEDS)]
    lines = ["OHPL-full, five seeds (success % per seed; all five pooled):"]
    for (obj, mode), c in five.groupby(["object", "mode"], sort=False):
        lines.append(f"  {obj} {mode}: {' / '.join(f'{v:g}' for v in c['success_pct'])}; "
                     f"{c['successes'].sum()} / {c['runs'].sum()} = {_pct(c)}")
    return lines


def by_start_lines(runs: pd.DataFrame) -> list[str]:
    """Static success at the bottom starts against the middle and top ones, the first seeds."""
    st = runs[(runs["mode"] == "static") & (runs["seed"] <= FIRST_SEEDS)]
    bottom = st["start"].isin(BOTTOM)
    lines = [f"Static, seeds 0-{FIRST_SEEDS}, bottom starts ({', '.join(BOTTOM)}) against middle and top (success %):"]
    for arch in ARCHS:
        a = st["arch"] == arch
        lines.append(f"  {arch}: bottom {100 * st[a & bottom]['success'].mean():.1f}, "
                     f"middle and top {100 * st[a & ~bottom]['success'].mean():.1f}")
    return lines


def first_action_lines(actions: pd.DataFrame, s: pd.DataFrame) -> list[str]:
    """The floating-object figures of the agents' first greedy actions (``ohpl.analysis.first_actions``)
    beside their moving success."""
    zoom_in = lambda x: int((x == "zoom_in").sum())  # noqa: E731
    g = actions.groupby(["object", "arch", "seed"]).agg(moving=("moving", zoom_in), static=("static", zoom_in),
                                                        pasted=("moving_with_platform", zoom_in)).reset_index()
    g = g.merge(s[s["mode"] == "moving"][["object", "arch", "seed", "success_pct"]])
    never, some = g[g["moving"] == 0], g[g["moving"] > 0]
    same = (actions["static"] == actions["moving_with_platform"]).sum()
    return [
        f"First greedy actions, light left, {actions['start'].nunique()} starts per agent:",
        f"  pasted platform gives the static view's action: {same} of {len(actions)}",
        f"  {len(never)} agents never choose zoom in on the moving view: "
        + ", ".join(f"{o} {a} s{n} ({p:g} %)" for o, a, n, p in never[["object", "arch", "seed", "success_pct"]].values)
        + f"; on the static view they choose it from {never['static'].min()}-{never['static'].max()} starts",
        f"  the other {len(some)} choose it from {some['moving'].min()}-{some['moving'].max()} starts and reach "
        f"{some['success_pct'].min():g}-{some['success_pct'].max():g} % moving; Pearson r (zoom-in starts, moving "
        f"success) over all {len(g)}: {g['moving'].corr(g['success_pct']):.2f}"]


def spread_lines(runs: pd.DataFrame, s: pd.DataFrame, actions: pd.DataFrame | None = None) -> list[str]:
    """Every figure of the seed spread, the first actions' where ``actions`` is given."""
    return (pooled_lines(s) + paired_lines(s) + per_object_lines(s) + five_seed_lines(s) + by_start_lines(runs)
            + (first_action_lines(actions, s) if actions is not None else []))
