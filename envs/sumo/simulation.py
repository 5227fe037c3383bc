"""One SUMO simulation of Town06 behind libsumo (in-process) or TraCI (a SUMO server, optionally ``sumo-gui``).

libsumo runs one simulation per process: the env that resets last owns it, and an env whose simulation another
env has taken over refuses to step (:class:`SimulationTakenError`). Several envs in one program run in
subprocesses (SB3's ``SubprocVecEnv``, gymnasium's ``AsyncVectorEnv``), one libsumo each, or on the traci backend.
The simulation starts once (``start`` or ``load``) and saves its empty state after one step; a reset removes the
vehicles and loads that state (``loadState``, ~2 ms where a reload of the network takes ~80 ms). A loaded state
does not restore SUMO's random generator (measured with 1.28), so by default nothing in SUMO draws from it: the
env's generator gives the placements, departures, destinations and speed factors, and the drivers do not dawdle
(Krauss' sigma 0). With dawdling (config ``dawdling`` > 0), a reset reloads SUMO with a ``--seed`` drawn from the
env's generator instead. Either way a seed gives the same episode.
"""

from __future__ import annotations

import itertools
import os
import tempfile
from importlib import resources
from typing import Any

from sb3_adherence.envs.sumo.town06 import network_path

_libsumo_owner: SumoSimulation | None = None
_labels = itertools.count()


class SimulationTakenError(RuntimeError):
    """Another LaneChangeSumo-v0 env of this process has reset the one libsumo simulation since this one did."""


def vehicle_types_path() -> str:
    """The additional file with the vehicle types (one per lane-change model)."""
    return str(resources.files("sb3_adherence.envs.sumo").joinpath("data", "vehicle_types.add.xml"))


def sumo_options(step_length: float, lane_change_model: str, seed: int) -> list[str]:
    """SUMO's command-line options (everything but the binary).

    :param step_length: the simulation step [s]
    :param lane_change_model: "LC2013" or "SL2015" (the sublane model needs a lateral resolution)
    :param seed: SUMO's random seed
    :return: the options
    """
    options = [
        "-n", network_path(), "-a", vehicle_types_path(), "--step-length", str(step_length), "--seed", str(seed),
        "--no-step-log", "--no-warnings", "--time-to-teleport", "-1", "--collision.action", "warn",
    ]  # fmt: skip
    if lane_change_model == "SL2015":
        options += ["--lateral-resolution", "0.8"]
    return options


class SumoSimulation:
    """A SUMO simulation; :attr:`api` is libsumo's module or a TraCI connection (the same domains: vehicle, ...).

    :param backend: "libsumo" or "traci"
    :param gui: run ``sumo-gui`` (traci only)
    """

    def __init__(self, backend: str, gui: bool = False) -> None:
        self.backend, self.gui = backend, gui
        self.api: Any = None
        self._label: str | None = None
        self._options: list[str] | None = None
        handle, self._state_file = tempfile.mkstemp(prefix="lane_change_sumo_", suffix=".xml")
        os.close(handle)

    def restart(self, options: list[str], reload: bool) -> Any:
        """The simulation at its first state (no vehicles); :attr:`api`.

        :param options: SUMO's options (:func:`sumo_options`); new options (or a libsumo simulation another env
            has used since) start the simulation anew
        :param reload: reload SUMO with ``options`` even if they are unchanged (to reseed its generator)
        :return: the API
        """
        owned = self.backend == "traci" or _libsumo_owner is self
        if not reload and owned and options == self._options:
            # Vehicles still in the network when a state is loaded stop every vehicle inserted afterwards (1.28).
            for vehicle in self.api.vehicle.getIDList():
                self.api.vehicle.remove(vehicle)
            self.api.simulationStep()
            self.api.simulation.loadState(self._state_file)
        else:
            self._load(options)
            # Saved after a first step: vehicles inserted after loading a state saved before any step stand still.
            self.api.simulationStep()
            self.api.simulation.saveState(self._state_file)
            self._options = options
        return self.api

    def _load(self, options: list[str]) -> Any:
        global _libsumo_owner
        if self.backend == "libsumo":
            import libsumo

            if _libsumo_owner is None:
                libsumo.start(["sumo", *options])
            else:
                libsumo.load(options)
            _libsumo_owner, self.api = self, libsumo
            return self.api
        import sumo
        import traci

        if self._label is None:
            self._label = f"LaneChangeSumo-{next(_labels)}"
            binary = "sumo-gui" if self.gui else "sumo"
            traci.start([f"{sumo.SUMO_HOME}/bin/{binary}", *options], label=self._label)
            self.api = traci.getConnection(self._label)
        else:
            self.api.load(options)
        return self.api

    def check_owned(self) -> None:
        """Raise if another env's reset has taken this process's libsumo simulation."""
        if self.backend == "libsumo" and _libsumo_owner is not self:
            raise SimulationTakenError(
                "Another LaneChangeSumo-v0 env in this process has reset since this one did: libsumo runs one "
                "simulation per process. Run several envs in subprocesses (SubprocVecEnv / AsyncVectorEnv) or "
                "pass config={'backend': 'traci'}; or reset this env to take the simulation back."
            )

    def close(self) -> None:
        """End the simulation (libsumo's only if this one owns it)."""
        global _libsumo_owner
        if self.backend == "libsumo":
            if _libsumo_owner is self:
                self.api.close()
                _libsumo_owner = None
        elif self._label is not None:
            self.api.close()
            self._label = None
        self.api, self._options = None, None
        if os.path.exists(self._state_file):
            os.remove(self._state_file)
