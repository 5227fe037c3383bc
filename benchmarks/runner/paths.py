"""Where the benchmarks read their inputs and write their results."""

from __future__ import annotations

import os

#: The repository root (the zoo files are in ``zoo_configs/`` there).
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
#: The committed results (written only with ``--output``) and the default run cache (``runs/``, committed too).
RESULTS = os.path.join(ROOT, "benchmarks", "results")
#: Where reports go unless ``--output`` or ``--results-dir`` is given (git-ignored).
SCRATCH = os.path.join(ROOT, "logs", "benchmarks")
