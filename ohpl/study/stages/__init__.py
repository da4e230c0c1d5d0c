"""The study's stages, one module each: every module here that defines ``STAGE``
(``ohpl.study.stage.Stage``) is a stage; ``declared()`` finds them, in their notebooks' order."""

from __future__ import annotations

import importlib
import pkgutil
from functools import lru_cache

from ohpl.study.stage import Stage


@lru_cache(maxsize=None)
def declared() -> dict[str, Stage]:
    """Every stage of this folder, by name, in running order (their notebooks' order)."""
    modules = [importlib.import_module(f"{__name__}.{m.name}") for m in pkgutil.iter_modules(__path__)]
    found = [getattr(module, "STAGE", None) for module in modules]
    stages = sorted((s for s in found if isinstance(s, Stage)), key=lambda s: s.notebook)
    order = [s.name for s in stages]
    for s in stages:
        early = order[:order.index(s.name)]
        late = [r for r in s.reads if r not in early]
        if late or not set(s.beside) <= set(s.reads):
            raise ValueError(f"stage {s.name} reads {late or list(s.beside)}, which is not a stage before it")
    return {s.name: s for s in stages}
