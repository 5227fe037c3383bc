"""Environments of sb3-adherence (installed as ``sb3_adherence.envs``)."""
