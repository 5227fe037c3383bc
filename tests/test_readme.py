"""The README as a new user follows it: every ```python block runs on its own, every command names what exists.

Each block runs in a fresh namespace in an empty directory (blocks write models and logs to the working
directory), so a block that needs an import it does not make fails here. Blocks that train use small budgets
that the README states (a few seconds each).
"""

import importlib.util
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


def blocks(language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", README, flags=re.MULTILINE | re.DOTALL)


PYTHON_BLOCKS = blocks("python")


def test_the_readme_has_python_blocks():
    assert len(PYTHON_BLOCKS) >= 3


@pytest.mark.parametrize("index", range(len(PYTHON_BLOCKS)))
@pytest.mark.usefixtures("one_torch_thread")
def test_python_block_runs_on_its_own(index, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(PYTHON_BLOCKS[index], f"README.md python block {index}", "exec"), {"__name__": "__readme__"})


def shell_commands() -> list[list[str]]:
    """The commands of the README's bash blocks (continuation lines joined, comments dropped)."""
    commands = []
    for block in blocks("bash"):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("#", 1)[0].strip()
            if line:
                commands.append(shlex.split(line))
    return commands


def test_every_command_runs_what_exists_in_the_project_environment():
    commands = shell_commands()
    assert ["source", ".venv/bin/activate"] in commands  # bare `python` below needs it (said at the top)
    assert commands.index(["source", ".venv/bin/activate"]) < min(
        i for i, command in enumerate(commands) if command[0] == "python"
    )
    for command in commands:
        if command[0] == ".venv/bin/python":  # works with or without the activation
            command = ["python", *command[1:]]
        if command[0] != "python":
            assert command[0] in ("make", "source"), command
            continue
        if command[1] == "-m":
            spec = importlib.util.find_spec(command[2])
            assert spec is not None, command
            if command[2].split(".")[0] == "benchmarks":  # run from the repository root: the checkout's, not installed
                assert Path(spec.origin).is_relative_to(ROOT / "benchmarks"), command
        else:
            assert (ROOT / command[1]).is_file(), command
    for target in (command[1] for command in commands if command[0] == "make"):
        assert re.search(rf"^{target}:", (ROOT / "Makefile").read_text(), flags=re.MULTILINE), target


def test_tools_named_in_the_readme_live_in_the_project_environment():
    # Outside a bash block the README names tools by their .venv path, which works without activation.
    for tool in re.findall(r"`\.venv/bin/(\w+)", README):
        assert (ROOT / ".venv" / "bin" / tool).exists() or not (ROOT / ".venv").exists(), tool
