"""The simulated human: what the learner meets and never sees inside.

- :mod:`.compliance`: the human's compliance laws (constant, contextual, drifting, trust): the truth;
- :mod:`.driver`: :class:`SimulatedHumans`, the one implementation of "the human responds to a recommendation",
  over N humans at once (the batched env's), and :class:`SimulatedDriver`, one of them (the wrapper's);
- :mod:`.wrapper`: :class:`HumanComplianceWrapper`, which puts a simulated human in the loop of any Discrete env.
"""

from sb3_adherence.human.compliance import (
    ConstantCompliance,
    ContextualCompliance,
    DriftingCompliance,
    HumanCompliance,
    TrustCompliance,
    linear_drift,
)
from sb3_adherence.human.driver import SimulatedDriver, SimulatedHumans
from sb3_adherence.human.wrapper import HumanComplianceWrapper

__all__ = [
    "ConstantCompliance",
    "ContextualCompliance",
    "DriftingCompliance",
    "HumanCompliance",
    "HumanComplianceWrapper",
    "SimulatedDriver",
    "SimulatedHumans",
    "TrustCompliance",
    "linear_drift",
]
