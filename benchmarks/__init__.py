"""The benchmarks of sb3-adherence: experiment scripts on a shared runner (``benchmarks.runner``).

Every experiment runs as a module from the repository root, e.g. ``python -m benchmarks.adherence_map --preset tiny
--results-dir /tmp/map``. The runner is experiment code, not part of the installed library: it reads the
checkout's ``zoo_configs/``, writes ``benchmarks/results/`` and caches runs there, so it lives beside them in the
repository rather than in the ``sb3_adherence`` package, and ``python -m`` from the root imports it as a package
(no path manipulation); the tests import it the same way (pytest's ``pythonpath`` is the root).
"""
