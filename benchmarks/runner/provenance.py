"""What every benchmark result records: the commit, the command, the machine and the date."""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
import sys
from collections import Counter
from collections.abc import Iterable

from benchmarks.runner.paths import ROOT


def provenance() -> dict[str, str]:
    """Describe the run: commit (with '+dirty' when the tree has changes), command, machine, date."""

    def git(*args: str) -> str:
        try:
            return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return ""

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    # Changed results and docs do not change what a benchmark measures; changed code does.
    if git("status", "--porcelain", "--untracked-files=no", "--", ".", ":!benchmarks/results", ":!*.md"):
        commit += "+dirty"
    commit += "".join(f" (code of {folder}, not of this checkout)" for folder in _code_outside(ROOT))
    processor = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            processor = next(line.split(":", 1)[1].strip() for line in cpuinfo if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {
        "commit": commit,
        "command": " ".join(["python", *_program(), *sys.argv[1:]]),
        "machine": f"{platform.system()} {platform.machine()}, {processor}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, {_torch_kernels()}",
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
    }


def _code_outside(checkout: str) -> list[str]:
    """The folders outside ``checkout`` that the package's code was imported from.

    An editable install maps ``sb3_adherence.envs`` to the folder it was installed from, so a benchmark started in
    another checkout (a git worktree) runs that folder's env code while its commit names the worktree's.
    """
    import sb3_adherence
    import sb3_adherence.envs

    checkout = os.path.realpath(checkout)
    folders = {os.path.dirname(os.path.realpath(module.__file__)) for module in (sb3_adherence, sb3_adherence.envs)}
    return sorted(folder for folder in folders if os.path.commonpath([folder, checkout]) != checkout)


def _torch_kernels() -> str:
    """The torch version and the CPU kernels it runs (a trained run's bits depend on them: docs/performance.md)."""
    import torch

    return f"torch {torch.__version__} ({torch.backends.cpu.get_cpu_capability()} kernels)"


def _program() -> list[str]:
    """How this process was started: ``-m benchmarks.x`` for a module run with ``python -m``, else the script."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    if spec is None:
        return sys.argv[:1]
    return ["-m", spec.name.removesuffix(".__main__")]


def provenance_markdown(recorded: dict[str, str] | None = None) -> str:
    """Provenance as markdown lines: ``recorded`` (e.g. taken when a long run started), or the current one."""
    return "\n".join(f"- {key}: `{value}`" for key, value in (recorded or provenance()).items()) + "\n"


def run_commits_markdown(commits: Iterable[str]) -> str:
    """A markdown line naming the commit(s) that made a report's cached runs, with the number of runs of each.

    Cached runs are reused while their inputs (budget, method, env config, zoo file) match, whatever the code, so a
    report may hold runs of several commits; the line says so, and what a reader should check then.
    """
    counts = Counter(str(commit) for commit in commits)
    line = "- runs made at commit(s): " + ", ".join(f"{commit} ({n})" for commit, n in sorted(counts.items()))
    if len(counts) > 1:
        line += (
            " (runs are reused across commits while their inputs match; the code is not in the cache key, so "
            "a run redone at the current commit should reproduce its cached result)"
        )
    return line


def write_report(path: str | os.PathLike | None, text: str) -> None:
    """Print a benchmark's markdown report and write it to ``path`` (None: print it only)."""
    print(text)
    if path is None:
        return
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as file:
        file.write(text)
