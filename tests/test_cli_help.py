"""``ohpl --help`` as documentation: a description and an example per subcommand, help and the real
default for every option, and the flags the docs use exist in the parser."""

import argparse
import re
import shlex
from pathlib import Path

import pytest

from ohpl import cli

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", REPO / "docs" / "STUDY.md"]


def subcommands():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return parser, sub.choices


def options(parser):
    return [a for a in parser._actions if a.option_strings and a.dest != "help"]


def test_every_subcommand_has_a_description_and_an_example_that_parses():
    parser, subs = subcommands()
    for name, sub in subs.items():
        assert sub.description and len(sub.description) > 40, name
        assert sub.epilog and sub.epilog.startswith("example:"), name
        example = shlex.split(sub.epilog.splitlines()[1])
        assert example[:2] == ["ohpl", name]
        parser.parse_args(example[1:])  # exits 2 on a flag the parser does not know
        assert example[1] in sub.format_help() and "\n  ohpl " in sub.format_help()  # one line, not re-wrapped


def test_every_option_has_help_and_states_its_real_default():
    _, subs = subcommands()
    for name, sub in subs.items():
        for action in options(sub):
            assert action.help, f"{name} {action.option_strings[0]} has no help"
            if action.default not in (None, False, argparse.SUPPRESS) and not action.required:
                shown = f"{action.default:g}" if isinstance(action.default, float) else str(action.default)
                assert "default" in action.help and shown in action.help, (name, action.option_strings, action.help)


def test_the_documented_defaults_are_the_code_defaults():
    from ohpl.proxy.agent import DQNConfig

    assert (cli.EPISODES, cli.CHECKPOINT_EVERY) == (DQNConfig().episodes, DQNConfig().checkpoint_every)
    _, subs = subcommands()
    arch = next(a for a in options(subs["train"]) if a.dest == "arch")
    assert set(arch.choices) == {"base", "full", "aug", "drq", "svea"}
    assert all(name in arch.help for name in ("aug", "drq", "svea"))
    assert cli.DEFAULT_START_BOX == DQNConfig().start_box


def documented_commands(text):
    """Every ``ohpl SUB ...`` command in the code blocks and inline code of ``text``, and every
    other inline ``--flag``."""
    blocks = re.findall(r"```(?:bash)?\n(.*?)```", text, re.S)
    spans = re.findall(r"`([^`\n]+)`", re.sub(r"```.*?```", "", text, flags=re.S))
    commands, loose = [], []
    for chunk in [line for b in blocks for line in b.splitlines()] + spans:
        for part in re.split(r"&&|;|\|", chunk.split("  #")[0]):
            words = part.split()
            if len(words) >= 2 and words[0] == "ohpl":
                commands.append(words[1:])
            elif words and words[0].startswith("--"):
                loose.append(words[0].split("=")[0])
    return commands, loose


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_the_flags_the_docs_use_are_the_parsers(doc):
    _, subs = subcommands()
    flags = {name: {s for a in options(sub) for s in a.option_strings} for name, sub in subs.items()}
    commands, loose = documented_commands(doc.read_text())
    assert commands
    for words in commands:
        assert words[0] in subs, f"{doc.name}: unknown subcommand in `ohpl {' '.join(words)}`"
        for word in words[1:]:
            if word.startswith("--"):
                assert word.split("=")[0] in flags[words[0]], f"{doc.name}: `ohpl {words[0]}` has no {word}"
    everywhere = set().union(*flags.values())
    for flag in loose:
        assert flag in everywhere, f"{doc.name}: {flag} is no option of any subcommand"


@pytest.mark.slow
def test_the_readme_try_a_trained_agent_commands_run_within_a_minute_each(tmp_path):
    """The README's first commands use a committed agent; reaching needs the YCB mug."""
    import os
    import subprocess
    import sys
    import time

    section = (REPO / "README.md").read_text().split("## Try a trained agent", 1)[1].split("\n## ", 1)[0]
    commands = [line for line in re.findall(r"```bash\n(.*?)```", section, re.S)[0].splitlines() if line.strip()]
    assert [c.split()[1] for c in commands] == ["localise", "reach"]
    for command in commands:
        if " reach " in command and not os.environ.get("OHPL_YCB_DIR"):
            continue
        argv = [w.replace("results/", f"{REPO}/results/") for w in shlex.split(command)]
        start = time.monotonic()
        res = subprocess.run([sys.executable, "-m", "ohpl", *argv[1:]], capture_output=True, text=True, cwd=tmp_path,
                             timeout=120)
        assert res.returncode == 0, res.stderr
        assert time.monotonic() - start < 60, command
    assert (tmp_path / "mug.gif").is_file()
