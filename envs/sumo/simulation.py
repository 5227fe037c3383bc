"""One SUMO simulation of Town06 behind libsumo (in-process) or TraCI (a SUMO server, optionally ``sumo-gui``).

The simulation starts once (``start`` or ``load``) and saves its empty state after one step; a reset removes the
vehicles and loads that state (``loadState``, ~2 ms where a reload of the network takes ~80 ms). A loaded state
does not restore SUMO's random generator (measured with 1.28), so by default nothing in SUMO draws from it: the
env's generator gives the placements, departures, destinations and speed factors, and the drivers do not dawdle
(Krauss' sigma 0). With dawdling (config ``dawdling`` > 0), a reset reloads SUMO with a ``--seed`` drawn from the
env's generator instead. Either way a seed gives the same episode.

libsumo runs one simulation per process. Envs of one process (a training env and its evaluation env) take turns
in it: an env that resets or steps while another holds the simulation saves the other's state to that env's file
and loads its own (a few ms per turn). A state file holds the vehicles, the signal and the time, but not SUMO's
generator nor every internal of the lane-change models, so an episode interrupted by another env's turn may go on
a little differently than it would alone (still the same for the same sequence of calls). Several envs that step
together belong in subprocesses (SB3's ``SubprocVecEnv``, gymnasium's ``AsyncVectorEnv``), one libsumo each, or on
the traci backend (a SUMO server per env).
"""

from __future__ import annotations

import itertools
import os
import tempfile
from importlib import resources
from typing import Any

from sb3_adherence.envs.sumo.town06 import network_path

_libsumo_owner: SumoSimulation | None = None  # the simulation whose vehicles libsumo holds
_libsumo_options: list[str] | None = None  # what libsumo was last started or loaded with (None: not running)
_labels = itertools.count()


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
        self._options: list[str] | None = None  # the options the empty state was saved with
        self._empty_state, self._own_state = _temporary_file(), _temporary_file()
        self._suspended = False

    def restart(self, options: list[str], reload: bool) -> Any:
        """The simulation at its first state (no vehicles); :attr:`api`.

        :param options: SUMO's options (:func:`sumo_options`); new options start SUMO anew
        :param reload: reload SUMO with ``options`` even if they are unchanged (to reseed its generator)
        :return: the API
        """
        self._take_turn()
        if reload or options != self._options or not self._running(options):
            self._load(options)
            # Saved after a first step: vehicles inserted after loading a state saved before any step stand still.
            self.api.simulationStep()
            self.api.simulation.saveState(self._empty_state)
            self._options = options
        else:
            self._load_state(self._empty_state)
        self._suspended = False
        return self.api

    def resume(self) -> bool:
        """Take this process's libsumo simulation back if another env has used it since; return whether it did.

        :return: True when this env's state was loaded again (the caller re-applies what the state file lacks)
        """
        if self.backend != "libsumo" or _libsumo_owner is self:
            return False
        self._take_turn()
        if not self._running(self._options):
            self._load(self._options)
        self._load_state(self._own_state)
        self._suspended = False
        return True

    def _take_turn(self) -> None:
        """Make this simulation libsumo's, saving the state of the one that had it."""
        global _libsumo_owner
        if self.backend != "libsumo" or _libsumo_owner is self:
            return
        if _libsumo_owner is not None:
            _libsumo_owner.api.simulation.saveState(_libsumo_owner._own_state)
            _libsumo_owner._suspended = True
        import libsumo

        _libsumo_owner, self.api = self, libsumo

    def _running(self, options: list[str] | None) -> bool:
        """Whether SUMO runs with ``options`` (libsumo: loaded last; traci: this env's server)."""
        if self.backend == "libsumo":
            return options is not None and _libsumo_options == options
        return self._label is not None

    def _load_state(self, path: str) -> None:
        # Vehicles still in the network when a state is loaded stop every vehicle inserted afterwards (1.28).
        for vehicle in self.api.vehicle.getIDList():
            self.api.vehicle.remove(vehicle)
        self.api.simulationStep()
        self.api.simulation.loadState(path)

    def _load(self, options: list[str]) -> None:
        global _libsumo_options
        if self.backend == "libsumo":
            if _libsumo_options is None:
                self.api.start(["sumo", *options])
            else:
                self.api.load(options)
            _libsumo_options = options
            return
        import sumo
        import traci

        if self._label is None:
            self._label = f"LaneChangeSumo-{next(_labels)}"
            binary = "sumo-gui" if self.gui else "sumo"
            traci.start([f"{sumo.SUMO_HOME}/bin/{binary}", *options], label=self._label)
            self.api = traci.getConnection(self._label)
        else:
            self.api.load(options)

    def close(self) -> None:
        """End the simulation (libsumo's only while this one holds it) and remove its state files."""
        global _libsumo_owner, _libsumo_options
        if self.backend == "libsumo":
            if _libsumo_owner is self:
                self.api.close()
                _libsumo_owner, _libsumo_options = None, None
        elif self._label is not None:
            self.api.close()
            self._label = None
        self.api, self._options = None, None
        for path in (self._empty_state, self._own_state):
            if os.path.exists(path):
                os.remove(path)


def _temporary_file() -> str:
    handle, path = tempfile.mkstemp(prefix="lane_change_sumo_", suffix=".xml")
    os.close(handle)
    return path
