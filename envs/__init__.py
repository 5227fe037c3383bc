"""Environments of sb3-adherence.

``sb3_adherence.envs.lane_change`` (the paper's lane-change scenario) compiles numba kernels, so it is not imported
here: ``gym.make("LaneChange-v0")`` loads it on demand.
"""
