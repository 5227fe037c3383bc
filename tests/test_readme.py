"""The README and the docs pages as a new user follows them: every ```python block runs on its own, every command
names what exists.

Each block runs in a fresh namespace in an empty directory (blocks write models and logs to the working
directory), so a block that needs an import it does not make fails here. Blocks that train use small budgets
that the page states (a few seconds each). Links and cross-references inside the docs site are checked by
``make docs`` (warnings are errors); the README's own links are checked here.
"""

import importlib.util
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
PAGES = [README, *sorted(path for path in (ROOT / "docs").rglob("*.md") if "_build" not in path.parts)]


def page_id(page: Path) -> str:
    return str(page.relative_to(ROOT))


def blocks(page: Path, language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", page.read_text(), flags=re.MULTILINE | re.DOTALL)


PYTHON_BLOCKS = [(page, index, block) for page in PAGES for index, block in enumerate(blocks(page, "python"))]


def test_the_readme_and_the_docs_have_python_blocks():
    assert len(blocks(README, "python")) >= 2  # the quick start
    assert len({page for page, _, _ in PYTHON_BLOCKS} - {README}) >= 4


@pytest.mark.parametrize(
    ("page", "index", "block"), PYTHON_BLOCKS, ids=[f"{page_id(page)}-{index}" for page, index, _ in PYTHON_BLOCKS]
)
@pytest.mark.usefixtures("one_torch_thread")
def test_python_block_runs_on_its_own(page, index, block, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(block, f"{page_id(page)} python block {index}", "exec"), {"__name__": "__readme__"})


def shell_commands(page: Path) -> list[list[str]]:
    """The commands of a page's bash blocks (continuation lines joined, comments dropped)."""
    commands = []
    for block in blocks(page, "bash"):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("#", 1)[0].strip()
            if line:
                commands.append(shlex.split(line))
    return commands


def runs_what_exists(command: list[str]) -> bool:
    """Whether ``python FILE`` or ``python -m MODULE`` names a file of the repository or an installed module.

    ``python -m benchmarks.x`` runs ``benchmarks/x.py`` from the repository root, which the tests do not put on
    ``sys.path``: a module counts when its file is there.
    """
    if command[1] == "-m":
        module = command[2]
        return (ROOT / f"{module.replace('.', '/')}.py").is_file() or importlib.util.find_spec(module) is not None
    return (ROOT / command[1]).is_file()


@pytest.mark.parametrize("page", PAGES, ids=page_id)
def test_every_command_runs_what_exists_in_the_project_environment(page):
    commands = shell_commands(page)
    bare_python = [i for i, command in enumerate(commands) if command[0] == "python"]
    if bare_python:  # bare `python` needs the activation first (`.venv/bin/python` works without it)
        assert ["source", ".venv/bin/activate"] in commands[: bare_python[0]], page_id(page)
    for command in commands:
        if command[0] in ("python", ".venv/bin/python"):
            assert runs_what_exists(command), command
        else:
            assert command[0] in ("make", "source"), command
    makefile = (ROOT / "Makefile").read_text()
    for target in (command[1] for command in commands if command[0] == "make"):
        assert re.search(rf"^{target}:", makefile, flags=re.MULTILINE), target


def test_the_readme_starts_with_make_demo_and_make_test():
    assert shell_commands(README)[:2] == [["make", "demo"], ["make", "test"]]


def test_the_readme_links_to_files_that_exist():
    targets = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README.read_text())
    local = [target for target in targets if not re.match(r"\w+:", target)]
    assert local, "the README links to its docs pages and reports"
    assert [target for target in local if not (ROOT / target).exists()] == []


@pytest.mark.parametrize("page", PAGES, ids=page_id)
def test_tools_named_live_in_the_project_environment(page):
    # Outside a bash block the pages name tools by their .venv path, which works without activation.
    for tool in re.findall(r"`\.venv/bin/(\w+)", page.read_text()):
        assert (ROOT / ".venv" / "bin" / tool).exists() or not (ROOT / ".venv").exists(), tool
