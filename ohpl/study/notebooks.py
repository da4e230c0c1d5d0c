"""The study's notebooks as files: the normal form committed, and the digest of what they run.

JupyterLab adds to a notebook it opens, runs and saves: the kernel's ``language_info``, widget
state, cell metadata (``jupyter``, ``execution``), execution counts and outputs. None of it changes
what a stage computes, so

- ``source_digest(nb)`` keys a stage by its code cells' sources and tags (the ``parameters`` tag
  included) alone: saving, running or editing a Markdown cell leaves every stage key as it was;
- ``normalise(nb)`` is the form committed under ``notebooks/`` (each cell's type, id, source and
  tags; the kernelspec; no outputs), which a test checks. ``pre_save_hook`` gives it to JupyterLab
  for the notebooks of that folder (this module is a jupyter_server extension that registers it,
  enabled by ``jupyter-config/``, which environment.txt installs), so that a notebook saved there
  leaves ``git status`` clean unless its code changed; the study's executed copies, with their
  outputs, are in the run folder. ``python -m ohpl.study.notebooks FILE...``
  normalises files saved by another editor.
"""

from __future__ import annotations

import ast
import hashlib
import importlib
import json
import sys
from pathlib import Path

FOLDER = Path(__file__).resolve().parents[2] / "notebooks"  # the study's notebooks
KERNELSPEC = {"display_name": "Python 3 (ipykernel)", "language": "python", "name": "python3"}


def _lines(source) -> list[str]:
    text = "".join(source) if isinstance(source, list) else str(source)
    return text.splitlines(keepends=True)


def _tags(cell: dict) -> list[str]:
    return list(cell.get("metadata", {}).get("tags", []))


def normalise(nb: dict) -> dict:
    """``nb`` (nbformat 4 as a dict) as committed: each cell's type, id, source and tags, code cells
    without outputs or counts, the notebook's kernelspec and language name; nothing else."""
    cells = []
    for cell in nb["cells"]:
        out = {"cell_type": cell["cell_type"], "metadata": {"tags": _tags(cell)} if _tags(cell) else {},
               "source": _lines(cell.get("source", ""))}
        if "id" in cell:
            out["id"] = cell["id"]
        if cell["cell_type"] == "code":
            out |= {"execution_count": None, "outputs": []}
        if cell.get("attachments"):
            out["attachments"] = cell["attachments"]
        cells.append(out)
    kernelspec = nb.get("metadata", {}).get("kernelspec") or KERNELSPEC
    return {"cells": cells, "metadata": {"kernelspec": kernelspec, "language_info": {"name": "python"}},
            "nbformat": 4, "nbformat_minor": max(5, int(nb.get("nbformat_minor", 5)))}


def dumps(nb: dict) -> str:
    """The bytes nbformat writes (one-space indent, sorted keys, a final newline)."""
    return json.dumps(nb, indent=1, sort_keys=True, ensure_ascii=False) + "\n"


def normal_text(text: str) -> str:
    """``text`` (a notebook file's contents) in normal form."""
    return dumps(normalise(json.loads(text)))


def source_digest(notebook) -> str:
    """The SHA-256 of what ``notebook`` runs: its code cells' sources and tags, in order."""
    cells = json.loads(Path(notebook).read_text())["cells"]
    code = [["".join(_lines(c.get("source", ""))), _tags(c)] for c in cells if c["cell_type"] == "code"]
    return hashlib.sha256(json.dumps(code).encode()).hexdigest()


def notebook_parameters(notebook) -> dict:
    """The names and defaults declared by ``notebook``'s one ``parameters`` cell."""
    import papermill  # loaded only where a notebook's parameters are read

    nb = Path(notebook)
    if not nb.is_file():
        raise ValueError(f"notebook not found: {nb}")
    tagged = [c for c in json.loads(nb.read_text())["cells"] if "parameters" in c.get("metadata", {}).get("tags", [])]
    if len(tagged) != 1:
        raise ValueError(f"{nb} must have exactly one cell tagged 'parameters', it has {len(tagged)}")
    return {name: info["default"] for name, info in papermill.inspect_notebook(str(nb)).items()}


def notebook_defaults(notebook) -> dict:
    """Each parameter's default value: a literal, or a constant the notebook imports from the
    package (``from ohpl.proxy.task import T_MAX``, then ``t_max = T_MAX``): the package defines
    each default once. None for a default that is neither."""
    imported = {}
    for cell in json.loads(Path(notebook).read_text())["cells"]:
        if cell["cell_type"] == "code":
            code = "\n".join(l for l in "".join(_lines(cell["source"])).splitlines() if not l.lstrip().startswith(("%", "!")))
            for node in ast.walk(ast.parse(code)):
                if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "ohpl":
                    imported.update({a.asname or a.name: (node.module, a.name) for a in node.names})
    return {name: _value(source, imported) for name, source in notebook_parameters(notebook).items()}


def _value(source: str, imported: dict):
    try:
        return ast.literal_eval(source)
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        pass
    if source not in imported:
        return None
    module, name = imported[source]
    return getattr(importlib.import_module(module), name, None)


def pre_save_hook(model: dict, path: str, contents_manager=None, **kwargs) -> None:
    """jupyter_server's pre-save hook: a notebook of ``notebooks/`` is saved in normal form."""
    root = Path(getattr(contents_manager, "root_dir", ".") or ".")
    if model.get("type") == "notebook" and (root / path).resolve().parent == FOLDER:
        model["content"] = normalise(model["content"])


def _jupyter_server_extension_points():
    return [{"module": "ohpl.study.notebooks"}]


def _load_jupyter_server_extension(serverapp) -> None:
    """Enabled by ``jupyter-config/ohpl.json`` (installed by environment.txt)."""
    serverapp.contents_manager.register_pre_save_hook(pre_save_hook)


def main(argv=None) -> int:
    paths = sys.argv[1:] if argv is None else argv
    if not paths:
        print("usage: python -m ohpl.study.notebooks NOTEBOOK...  (rewrites each in normal form)", file=sys.stderr)
        return 2
    for path in map(Path, paths):
        text = path.read_text()
        if normal_text(text) != text:
            path.write_text(normal_text(text))
            print(f"normalised {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
