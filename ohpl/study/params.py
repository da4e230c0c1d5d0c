"""A study's params file: YAML read with ``yaml.safe_load``, ``extends: OTHER.yaml`` resolved (OTHER,
relative to the file, is read first; the file's keys replace its keys, and its ``stages`` sections
are laid over OTHER's stage by stage and key by key), and seed lists checked (``seed: N`` is read
as ``seeds: [N]``). Which keys a params file may hold is the runner's (``ohpl.study.runner``)."""

from __future__ import annotations

from pathlib import Path

from ohpl.provenance.bounded import load_yaml, read_text


MAX_EXTENDS = 16  # params files in one extends: chain
MAX_SEED = 2**32 - 1  # what every random generator of the study takes


def load_params(path, _extended_by=()) -> dict:
    """The parameters of a params file, with ``extends:`` resolved (see the module's docstring).
    Each file is read bounded (``ohpl.provenance.bounded``: a regular file, its size, nesting and aliases)."""
    path = Path(path)
    if len(_extended_by) >= MAX_EXTENDS:
        raise ValueError(f"{_extended_by[0]}: its extends: chain is over {MAX_EXTENDS} files long")
    data = load_yaml(read_text(path, "params file"), str(path))
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ValueError(f"{path} must hold a mapping of parameters, got {type(data).__name__}")
    if "extends" not in data:
        return data
    base = data.pop("extends")
    if not isinstance(base, str) or not base:
        raise ValueError(f"extends in {path} must name a params file, got {base!r}")
    chain = (*_extended_by, path.resolve())
    if (path.parent / base).resolve() in chain:
        raise ValueError(f"{path} extends {base}, which extends it in turn")
    merged = load_params(path.parent / base, chain)
    stages = {name: dict(section) for name, section in _sections(merged, path.parent / base).items()}
    for name, section in _sections(data, path).items():
        stages[name] = {**_without_other_seed_key(stages.get(name, {}), section), **section}
    merged = {**_without_other_seed_key(merged, data), **data}
    if stages:
        merged["stages"] = stages
    return merged


def _without_other_seed_key(base: dict, over: dict) -> dict:
    """``base`` less its ``seed`` or ``seeds`` where ``over`` gives the other one."""
    drop = {"seed": "seeds", "seeds": "seed"}
    return {k: v for k, v in base.items() if not (k in drop and drop[k] in over)}


def _sections(params: dict, path) -> dict:
    stages = params.get("stages") or {}
    if not isinstance(stages, dict) or not all(isinstance(v, dict) or v is None for v in stages.values()):
        raise ValueError(f"stages in {path} must map each stage to a mapping of its parameters")
    return {name: section or {} for name, section in stages.items()}


def check_seeds(value, name: str = "seeds", where: str = "params") -> list[int]:
    """A non-empty list of distinct non-negative integers (a single integer is a list of one)."""
    seeds = [value] if isinstance(value, int) and not isinstance(value, bool) else value
    if (not isinstance(seeds, list) or not seeds
            or any(isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= MAX_SEED for s in seeds)):
        raise ValueError(f"{name} in {where} must be a non-empty list of non-negative integers (at most "
                         f"{MAX_SEED}), got {_short(value)}")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"{name} in {where} repeats a seed: {_short(value)}")
    return list(seeds)


def seeds_of(section: dict, where: str) -> dict:
    """``section`` with ``seed: N`` read as ``seeds: [N]`` and every seed list checked."""
    section = dict(section)
    if "seed" in section:
        if "seeds" in section:
            raise ValueError(f"{where} gives both seed and seeds: keep one")
        section["seeds"] = check_seeds(section.pop("seed"), "seed", where)
    for name in ("seeds", "scratch_seeds"):
        if section.get(name) is not None or (name == "seeds" and name in section):
            section[name] = check_seeds(section[name], name, where)
    return section


def _short(value, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters (a message stays one readable line)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
