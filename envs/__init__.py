"""Environments of sb3-adherence: this folder ``envs/`` is installed as the package ``sb3_adherence.envs``.

``pyproject.toml`` maps it (``[tool.setuptools.package-dir]``), so ``envs/lane_change/`` is imported as
``sb3_adherence.envs.lane_change``: the paper's lane-change scenario, LaneChange-v0. It compiles numba kernels, so
it is not imported here: ``gym.make("LaneChange-v0")`` (registered by ``import sb3_adherence``) loads it on demand.
"""
