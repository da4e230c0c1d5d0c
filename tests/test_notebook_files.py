"""The committed notebooks as files: kept in normal form, and a save by JupyterLab changes no stage key
and leaves git clean (``ohpl.study.notebooks``)."""

import importlib
import json
import shutil
import subprocess

import pytest

from ohpl.study import notebooks, runner
from ohpl.study.params import load_params
from ohpl.study.stage import NOTEBOOKS, REPO

LANGUAGE_INFO = {"codemirror_mode": {"name": "ipython", "version": 3}, "file_extension": ".py",
                 "mimetype": "text/x-python", "name": "python", "nbconvert_exporter": "python",
                 "pygments_lexer": "ipython3", "version": "3.11.7"}
WIDGETS = {"application/vnd.jupyter.widget-state+json": {
    "state": {"0a1b": {"model_module": "@jupyter-widgets/controls", "model_module_version": "2.0.0",
                       "model_name": "FloatProgressModel", "state": {"value": 3, "max": 7}}},
    "version_major": 2, "version_minor": 0}}


def test_committed_notebooks_are_in_normal_form():
    for stem in runner.STAGES.values():
        path = NOTEBOOKS / f"{stem}.ipynb"
        text = path.read_text()
        assert text == notebooks.normal_text(text), f"{path} has drifted: normalise it (ohpl.study.notebooks)"
        assert all("id" in c for c in json.loads(text)["cells"]), f"{path}: a cell without an id"


def jupyterlab_save(root, name, edit=None):
    """What JupyterLab writes when a notebook is opened, run and saved (the kernel's language_info,
    widget state, cell metadata, counts and outputs), saved through jupyter_server's contents
    manager with the extensions its config enables."""
    from jupyter_server.services.contents.filemanager import FileContentsManager

    cm = FileContentsManager(root_dir=str(root))
    server = type("ServerApp", (), {"contents_manager": cm})()
    for module in enabled_server_extensions():
        importlib.import_module(module)._load_jupyter_server_extension(server)
    model = cm.get(name, content=True, type="notebook")
    nb = model["content"]
    nb.metadata["language_info"] = LANGUAGE_INFO
    nb.metadata["widgets"] = WIDGETS
    for k, cell in enumerate(nb.cells):
        cell.metadata["jupyter"] = {"source_hidden": False}
        if cell.cell_type == "code":
            cell.metadata["execution"] = {"iopub.execute_input": "2026-01-01T00:00:00.000Z"}
            cell.execution_count = k + 1
            cell.outputs = [{"output_type": "stream", "name": "stdout", "text": ["ran\n"]}]
            if edit and "parameters" in cell.metadata.get("tags", []):
                cell.source = edit(cell.source)
    cm.save(model, name)


def enabled_server_extensions():
    """The ohpl server extensions that jupyter_server's config (environment.txt installs it) enables."""
    from jupyter_server.extension.config import ExtensionConfigManager
    from jupyter_server.serverapp import ServerApp

    found = ExtensionConfigManager(read_config_path=ServerApp().config_file_paths).get_jpserver_extensions()
    return [m for m, on in found.items() if on and m.startswith("ohpl")]


def git(repo, *args):
    return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, check=True).stdout


@pytest.fixture
def checkout(tmp_path, monkeypatch):
    """A git checkout of the notebooks, as the study's notebooks folder."""
    monkeypatch.setenv("JUPYTER_DATA_DIR", str(tmp_path / "jupyter"))  # the notary's signatures
    repo = tmp_path / "repo"
    shutil.copytree(NOTEBOOKS, repo / "notebooks")
    shutil.copy(REPO / ".gitignore", repo / ".gitignore")  # JupyterLab's checkpoints
    monkeypatch.setattr(notebooks, "FOLDER", (repo / "notebooks").resolve())
    git(tmp_path, "init", "-q", str(repo))
    git(repo, "add", "notebooks", ".gitignore")
    git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "notebooks")
    return repo


def keys(notebooks_dir):
    params = load_params(REPO / "params" / "paper.yaml")
    return runner.stage_hashes(runner.stage_parameters(params, notebooks_dir), notebooks_dir)


def test_a_jupyterlab_save_changes_no_stage_key_and_leaves_git_clean(checkout, monkeypatch):
    before = keys(checkout / "notebooks")
    for stem in runner.STAGES.values():
        jupyterlab_save(checkout, f"notebooks/{stem}.ipynb")
    assert git(checkout, "status", "--porcelain") == ""
    assert keys(checkout / "notebooks") == before
    monkeypatch.setattr(notebooks, "FOLDER", checkout / "elsewhere")  # without the hook: all JupyterLab adds
    for stem in runner.STAGES.values():
        jupyterlab_save(checkout, f"notebooks/{stem}.ipynb")
    saved = json.loads((checkout / "notebooks" / "01_capture.ipynb").read_text())
    assert saved["metadata"]["language_info"]["version"] and saved["metadata"]["widgets"]
    assert keys(checkout / "notebooks") == before  # the key ignores it all
    assert len(git(checkout, "status", "--porcelain").splitlines()) == len(runner.STAGES)


def test_an_edited_parameter_changes_its_stages_keys_and_git_sees_it(checkout):
    before = keys(checkout / "notebooks")
    jupyterlab_save(checkout, "notebooks/03_corruption.ipynb", edit=lambda source: source + "\nextra = 1")
    after = keys(checkout / "notebooks")
    assert {s for s in runner.STAGES if after[s] != before[s]} == {"corruption"}
    assert git(checkout, "status", "--porcelain").split() == ["M", "notebooks/03_corruption.ipynb"]
    committed = git(checkout, "diff")
    assert "extra = 1" in committed and "language_info" not in committed and "outputs" not in committed


def test_jupyter_server_enables_the_extension():
    assert enabled_server_extensions() == ["ohpl.study.notebooks"]


def test_the_hook_leaves_other_notebooks_alone(tmp_path):
    model = {"type": "notebook", "content": {"cells": [], "metadata": {"widgets": {}}}}
    notebooks.pre_save_hook(model, "elsewhere.ipynb", type("CM", (), {"root_dir": str(tmp_path)})())
    assert model["content"]["metadata"] == {"widgets": {}}


LAB = """
import pathlib, sys
import ohpl.study.notebooks
ohpl.study.notebooks.FOLDER = pathlib.Path(sys.argv[1]).resolve()  # the copy's notebooks, as the study's
from jupyterlab.labapp import main
sys.argv = ["jupyter-lab", "--no-browser", "--allow-root", "--ServerApp.ip=127.0.0.1", f"--ServerApp.port={sys.argv[2]}",
            "--ServerApp.token=ohpl-test", f"--ServerApp.root_dir={sys.argv[3]}"]
main()
"""


@pytest.mark.slow
@pytest.mark.skipif(not shutil.which("chromium"), reason="needs Debian's chromium (apt-get install chromium)")
def test_jupyterlab_in_headless_chromium_opens_and_autosaves_a_notebook_without_changing_it(checkout, tmp_path):
    """The real thing: JupyterLab opens a notebook in headless Chromium, starts its kernel and
    autosaves (virtual time); a copy outside ``notebooks/`` shows what it would have written."""
    import os
    import socket
    import sys
    import time
    import urllib.request

    shutil.copytree(checkout / "notebooks", checkout / "elsewhere")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "JUPYTER_RUNTIME_DIR": str(tmp_path / "runtime"), "JUPYTER_DATA_DIR": str(tmp_path / "jd")}
    server = subprocess.Popen([sys.executable, "-c", LAB, str(checkout / "notebooks"), str(port), str(checkout)],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(120):
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/api/status?token=ohpl-test", timeout=1)
                break
            except OSError:
                time.sleep(0.5)
        for folder in ("notebooks", "elsewhere"):
            subprocess.run(["chromium", "--headless=new", "--no-sandbox", "--disable-gpu",
                            f"--user-data-dir={tmp_path / ('chromium-' + folder)}", "--virtual-time-budget=200000",
                            "--dump-dom", f"http://127.0.0.1:{port}/lab/tree/{folder}/01_capture.ipynb?token=ohpl-test"],
                           capture_output=True, timeout=240)
    finally:
        server.terminate()
        server.wait(30)
    saved = (checkout / "elsewhere" / "01_capture.ipynb").read_text()
    assert json.loads(saved)["metadata"]["language_info"].get("version"), "JupyterLab saved nothing: no test"
    assert git(checkout, "status", "--porcelain", "--", "notebooks") == ""
    assert (checkout / "notebooks" / "01_capture.ipynb").read_text() == (NOTEBOOKS / "01_capture.ipynb").read_text()
