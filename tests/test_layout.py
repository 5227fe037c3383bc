"""The repository's layout: no import cycle in the package, no ``sys.path`` edits, no module over 500 lines.

Import cycles are found on the graph of module-level imports, read from each module's syntax tree (nothing is
imported). An edge ``a -> b`` means that running ``a``'s top level runs ``import b`` or ``from b import name``;
imports inside functions and under ``if TYPE_CHECKING:`` are not edges (they run later, or never). Where the
imported thing is a module, the edge goes to it: ``from sb3_adherence.human import driver`` and
``from sb3_adherence.human.driver import SimulatedDriver`` are edges to ``sb3_adherence.human.driver``; where it is a
name, to the module that defines it: ``from sb3_adherence.human import SimulatedDriver`` is an edge to the package
``sb3_adherence.human`` (its ``__init__``).

That importing a submodule first runs its packages' ``__init__`` is not an edge. A package ``__init__`` that imports
its own submodules is no cycle: Python puts the partly run package in ``sys.modules`` before the submodule runs, and
a submodule that imports a sibling module by its full name needs only that sibling's file. What fails is a submodule
taking a *name* from a package whose ``__init__`` has not reached it yet (``from sb3_adherence.adherence_dqn import
AdherenceDQN`` in a module that this ``__init__`` imports): that is the edge to the ``__init__``, which closes the
cycle ``__init__ -> submodule -> __init__``.
"""

import ast
import graphlib
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

REPOSITORY = Path(__file__).resolve().parent.parent
#: The import name of each package directory, as pyproject's package-dir maps them.
PACKAGE_DIRS = {"sb3_adherence": REPOSITORY / "sb3_adherence", "sb3_adherence.envs": REPOSITORY / "envs"}
MAX_MODULE_LINES = 500
LINE_LIMITED_DIRS = ("sb3_adherence", "envs", "benchmarks")
SYS_PATH_MUTATORS = {"insert", "append", "extend", "remove", "pop", "clear"}


def package_modules() -> dict[str, Path]:
    """{module name: file} of every module and package of ``sb3_adherence`` and ``sb3_adherence.envs``."""
    modules = {}
    for package, directory in PACKAGE_DIRS.items():
        for path in directory.rglob("*.py"):
            parts = path.relative_to(directory).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join((package, *parts))] = path
    return modules


def is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def module_level_imports(statements: list[ast.stmt]) -> Iterator[ast.Import | ast.ImportFrom]:
    """The import statements that run when the module runs: not in functions, not under ``if TYPE_CHECKING:``."""
    for statement in statements:
        if isinstance(statement, (ast.Import, ast.ImportFrom)):
            yield statement
        elif isinstance(statement, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        elif isinstance(statement, ast.If) and is_type_checking(statement.test):
            yield from module_level_imports(statement.orelse)
        else:  # class bodies, if/try/with/for/match blocks run with the module
            for child in ast.iter_child_nodes(statement):
                if isinstance(child, ast.stmt):
                    yield from module_level_imports([child])
                elif isinstance(child, (ast.excepthandler, ast.match_case)):
                    yield from module_level_imports(child.body)


def imported_modules(module: str, source: str, is_package: bool, modules: set[str]) -> set[str]:
    """The ``modules`` that ``module`` (of code ``source``) imports at its top level (the edges of the docstring)."""
    package = module if is_package else module.rpartition(".")[0]
    targets = set()
    for statement in module_level_imports(ast.parse(source).body):
        if isinstance(statement, ast.Import):
            targets.update(alias.name for alias in statement.names)
            continue
        base = statement.module or ""
        if statement.level:  # from . import x: x in this package; from .. import x: in its parent
            anchor = package.rsplit(".", statement.level - 1)[0]
            base = f"{anchor}.{base}" if base else anchor
        for alias in statement.names:
            submodule = f"{base}.{alias.name}"
            targets.add(submodule if submodule in modules else base)
    return targets & modules


def import_graph() -> dict[str, set[str]]:
    modules = package_modules()
    return {
        module: imported_modules(module, path.read_text(), path.name == "__init__.py", set(modules))
        for module, path in modules.items()
    }


def test_the_graph_sees_the_forms_of_import() -> None:
    graph = import_graph()
    # Full names to modules, names from a package's __init__, relative imports; the TYPE_CHECKING import and the
    # import inside a method of adherence_dqn.py are not edges.
    assert "sb3_adherence.adherence_dqn.adherence_dqn" in graph["sb3_adherence"]
    assert "sb3_adherence.adherence_dqn.offline" not in graph["sb3_adherence.adherence_dqn.adherence_dqn"]
    assert "sb3_adherence.envs.lane_change.kinematics" in graph["sb3_adherence.envs.lane_change.logic"]
    assert "sb3_adherence.human.driver" in graph["sb3_adherence.envs.lane_change.batch"]
    assert len(graph) > 25
    source = (
        "from . import a\nfrom .b import c\nfrom .. import d\nfrom ..q import *\nimport p.q.f\n"
        "if TYPE_CHECKING:\n    import p.q.e\nclass C:\n    import p.q.g\n    def m(self):\n        import p.q.h\n"
    )
    modules = {"p", "p.q", "p.q.a", "p.q.b", "p.d", "p.q.e", "p.q.f", "p.q.g", "p.q.h"}
    expected = {"p.q.a", "p.q.b", "p.d", "p.q", "p.q.f", "p.q.g"}
    assert imported_modules("p.q.m", source, False, modules) == expected
    # In the package's own __init__, "." is the package itself.
    assert imported_modules("p.q", "from . import a\nfrom .. import d", True, modules) == {"p.q.a", "p.d"}


def test_no_import_cycle_in_the_package() -> None:
    try:
        graphlib.TopologicalSorter(import_graph()).prepare()
    except graphlib.CycleError as error:
        pytest.fail(f"import cycle at module level: {' -> '.join(reversed(error.args[1]))}")


def sys_path_edits(source: str) -> Iterator[str]:
    """``line: code`` of each statement of ``source`` that changes ``sys.path``."""
    tree = ast.parse(source)
    sys_names, path_names = {"sys"}, set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            sys_names.update(alias.asname or alias.name for alias in node.names if alias.name == "sys")
        elif isinstance(node, ast.ImportFrom) and node.module == "sys":
            path_names.update(alias.asname or alias.name for alias in node.names if alias.name == "path")

    def is_sys_path(node: ast.expr) -> bool:
        if isinstance(node, ast.Subscript):
            node = node.value
        return (isinstance(node, ast.Name) and node.id in path_names) or (
            isinstance(node, ast.Attribute)
            and node.attr == "path"
            and isinstance(node.value, ast.Name)
            and node.value.id in sys_names
        )

    edits = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            if node.func.attr in SYS_PATH_MUTATORS and is_sys_path(node.func.value):
                edits.append(node)
        elif isinstance(node, (ast.Assign, ast.AugAssign, ast.AnnAssign)):
            if any(is_sys_path(target) for target in getattr(node, "targets", [getattr(node, "target", None)])):
                edits.append(node)
    for node in sorted(edits, key=lambda node: node.lineno):
        yield f"{node.lineno}: {ast.unparse(node)}"


def repository_python_files() -> list[Path]:
    return [
        path
        for path in sorted(REPOSITORY.rglob("*.py"))
        if not any(part.startswith(".") or part == "build" for part in path.relative_to(REPOSITORY).parts)
    ]


def test_sys_path_edits_are_found_in_code_not_in_text() -> None:
    source = (
        '"""Never sys.path.insert(0, here)."""\nimport sys as system\nfrom sys import path as search_path\n'
        'system.path.insert(0, "a")\nsearch_path.append("b")\nsystem.path[:0] = ["c"]\nsystem.path += ["d"]\n'
        'system.path = ["e"]\nprint(system.path.index("a"), "sys.path.extend")\n'
    )
    assert [int(edit.split(":")[0]) for edit in sys_path_edits(source)] == [4, 5, 6, 7, 8]


def test_no_sys_path_edits_in_the_repository() -> None:
    edits = [
        f"{path.relative_to(REPOSITORY)}:{edit}"
        for path in repository_python_files()
        for edit in sys_path_edits(path.read_text())
    ]
    assert not edits, "sys.path is changed (make the code an importable package instead):\n" + "\n".join(edits)


def test_no_module_over_500_lines() -> None:
    long_modules = {
        str(path.relative_to(REPOSITORY)): n_lines
        for directory in LINE_LIMITED_DIRS
        for path in sorted((REPOSITORY / directory).rglob("*.py"))
        if (n_lines := len(path.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert not long_modules, f"modules over {MAX_MODULE_LINES} lines (split them by idea): {long_modules}"


def test_the_packages_import_without_highway_env() -> None:
    packages = sorted(module for module, path in package_modules().items() if path.name == "__init__.py")
    code = f"import sys\nfor name in {packages!r}:\n    __import__(name)\nprint('highway_env' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.split() == ["False"], f"importing {packages} imports highway_env"
