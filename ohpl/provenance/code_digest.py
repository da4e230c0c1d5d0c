"""Digests of the package's own code, so that a cached result is reused only by the code that made it.

``module_digest("ohpl.proxy.agent")`` hashes the sources of ``ohpl.proxy.agent`` and of every ``ohpl`` module it
imports, directly or not (found by reading their import statements, also those inside functions),
plus the C kernel next to them. An agent records the digest of the code that trains it and a reach
model's runs the digest of the code that runs them; a change to any of those sources (the reward in
``ohpl/proxy/task.py``, say) makes them stale. ``notebook_digest(nb)`` covers the modules a study notebook
imports, and keys its stage; ``package_digest()`` covers every source of the package.
"""

from __future__ import annotations

import ast
import hashlib
import json
from functools import lru_cache
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]
EXTRA_SOURCES = ("proxy/filter_kernel.c", "proxy/filter_kernel_legacy.c")  # compiled at run time by ohpl.proxy.fused_filter


def _source(module: str) -> Path | None:
    parts = module.split(".")[1:]
    base = PACKAGE.joinpath(*parts)
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


def _imports(path: Path, module: str, tree: ast.AST | None = None) -> set[str]:
    """The ``ohpl`` modules that ``path`` (the source of ``module``) imports anywhere in its body."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree or ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{anchor}.{base}" if base else anchor
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)  # `from ohpl import env` names a module
    return {m for m in found if m.split(".")[0] == "ohpl" and _source(m) is not None}


@lru_cache(maxsize=None)
def closure(module: str) -> tuple[Path, ...]:
    """The source files of ``module`` and of every ``ohpl`` module it reaches (parents included)."""
    seen, todo = {}, [module]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        path = _source(name)
        if path is None:
            raise ValueError(f"no source for module {name!r} in {PACKAGE}")
        seen[name] = path
        parents = [".".join(name.split(".")[:i]) for i in range(1, name.count(".") + 1)]
        todo.extend(parents + sorted(_imports(path, name)))
    return tuple(sorted(set(seen.values())))


def _digest(paths) -> str:
    h = hashlib.sha256()
    for path in sorted(paths):
        h.update(str(path.relative_to(PACKAGE)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def module_digest(*modules: str) -> str:
    """One digest of the code that ``modules`` run (their import closure and the C kernel)."""
    paths = {p for m in modules for p in closure(m)} | {PACKAGE / e for e in EXTRA_SOURCES if (PACKAGE / e).is_file()}
    return _digest(paths)


def package_digest() -> str:
    """One digest of every source of the package."""
    return _digest([*PACKAGE.rglob("*.py"), *(PACKAGE / e for e in EXTRA_SOURCES if (PACKAGE / e).is_file())])


def notebook_digest(notebook) -> str:
    """One digest of the code a notebook runs: the ``ohpl`` modules its code cells import (IPython
    magics aside) and everything those reach."""
    modules = {"ohpl"}
    for cell in json.loads(Path(notebook).read_text())["cells"]:
        if cell["cell_type"] != "code":
            continue
        source = "".join(cell["source"])
        source = "\n".join(line for line in source.splitlines() if not line.lstrip().startswith(("%", "!")))
        try:
            tree = ast.parse(source)
        except SyntaxError:
            continue
        modules |= _imports(Path(notebook), "notebook", tree)
    return module_digest(*sorted(modules))
