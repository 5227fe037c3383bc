r"""Run rl_zoo3 with AdherenceDQN registered as ``adherence_dqn``.

rl_zoo3 has no plugin mechanism: its scripts read the dicts ``rl_zoo3.utils.ALGOS`` and
``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER`` / ``HYPERPARAMS_CONVERTER``, and fix ``--algo``'s choices when they
parse the command line. This launcher adds the entries in place, then calls rl_zoo3's own entry point with the rest
of the command line unchanged::

    python -m sb3_adherence.zoo train --algo adherence_dqn --env LaneChange-v0 \
        -conf zoo_configs/paper/adherence_dqn.yml -tb logs/tb
    python -m sb3_adherence.zoo enjoy --algo adherence_dqn --env LaneChange-v0 -f logs
    python -m sb3_adherence.zoo record_video --algo adherence_dqn --env LaneChange-v0 -f logs -n 300

``train`` checks the hyperparameter file before rl_zoo3 uses it (:class:`CheckedExperimentManager`): an empty file,
``learning_rate: fast``, a bool option given as ``"no"`` or a misspelt key stop it with one line naming the file, the
key and what to write, not a traceback from inside rl_zoo3. The Python expressions of the file (``policy_kwargs``
and the others of :data:`~sb3_adherence.zoo_config.EXPRESSION_KEYS`) are read by
:func:`~sb3_adherence.zoo_config.evaluate_zoo_expression`, which runs no code; rl_zoo3 would ``eval`` them.
The classes a file names (``callback``, ``env_wrapper``, ...) are imported, as rl_zoo3 imports them, and must be of
their kind (a ``callback`` a ``BaseCallback``). A ``-conf`` Python file (``.py``) is code and runs as such.

Importing this module imports ``sb3_adherence``, which registers ``LaneChange-v0``: that matters for
``record_video``, which has no ``--gym-packages`` option.

Two things rl_zoo3 does that look wrong but are not:

- Without a display server, SDL (behind pygame) probes Wayland first and prints
  ``error: XDG_RUNTIME_DIR is invalid or not set in the environment.`` before falling back to its offscreen driver,
  which renders correctly. ``record_video`` here asks for the offscreen driver directly when there is no display
  (and ``SDL_VIDEODRIVER`` is unset), so the message does not appear; the frames are the same.
- ``-optimize`` writes its report to ``<log folder>/<algo>/report_<env>_..._<unix second>.csv`` (and ``.pkl``)
  when the worker ends, so workers of one study that end in the same second write the same file. Nothing is lost:
  each report is a snapshot of the whole shared study (every worker's trials) read from ``--storage``, so the one
  written last holds every trial finished by then. The study in ``--storage`` is the record
  (``optuna.load_study(study_name=..., storage=...).trials_dataframe()``); give each worker its own ``-f`` to keep
  one report per worker.
"""

from __future__ import annotations

import os
import runpy
import sys
from collections.abc import Callable, Sequence
from typing import Any

import rl_zoo3.hyperparams_opt
import rl_zoo3.train
from rl_zoo3.enjoy import enjoy
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.train import train
from rl_zoo3.utils import ALGOS

from sb3_adherence.adherence_dqn.adherence_dqn import AdherenceDQN
from sb3_adherence.hyperparams import convert_adherence_dqn_params, sample_adherence_dqn_params
from sb3_adherence.zoo_config import ZooConfigError, check_zoo_hyperparameters, read_zoo_file

ALGO_NAME = "adherence_dqn"
PROG = "python -m sb3_adherence.zoo"


class CheckedExperimentManager(ExperimentManager):
    """rl_zoo3's experiment manager, checking the hyperparameters it reads (see the module docstring)."""

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """Read the file as rl_zoo3 does, after checking it; evaluate its expressions without ``eval``.

        :return: the hyperparameters for rl_zoo3 (expression strings replaced by their values) and those it saves
            in the run's ``config.yml`` (as written in the file)
        :raises ZooConfigError: naming the file, the key and what to write
        """
        if self.config.endswith((".yml", ".yaml")):
            read_zoo_file(self.config)  # rl_zoo3 fails on a missing, empty or non-mapping file with a raw traceback
        hyperparameters, saved_hyperparameters = super().read_hyperparameters()
        source = f"{self.config} (hyperparameters for {self.env_name.gym_id}"
        if self.custom_hyperparams:
            source += f", with --hyperparams {', '.join(sorted(self.custom_hyperparams))}"
        source += ")"
        return check_zoo_hyperparameters(hyperparameters, source, ALGOS[self.algo]), saved_hyperparameters


def register_with_rl_zoo3() -> None:
    """Add ``adherence_dqn`` to rl_zoo3's registries and make its ``train`` check files (idempotent).

    rl_zoo3's ``train`` builds the ``ExperimentManager`` named in its module: that name becomes
    :class:`CheckedExperimentManager`.
    """
    ALGOS[ALGO_NAME] = AdherenceDQN
    rl_zoo3.train.ExperimentManager = CheckedExperimentManager
    rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER[ALGO_NAME] = sample_adherence_dqn_params
    # Older rl_zoo3 releases have no converter registry (and no --trial-id).
    converters = getattr(rl_zoo3.hyperparams_opt, "HYPERPARAMS_CONVERTER", None)
    if converters is not None:
        converters[ALGO_NAME] = convert_adherence_dqn_params


def use_offscreen_video_without_display() -> None:
    """Select SDL's offscreen video driver when there is no display server and no driver was chosen.

    SDL would pick it anyway, after printing a misleading XDG_RUNTIME_DIR error while probing Wayland. Not
    ``dummy``: that driver renders black frames.
    """
    has_display = any(os.environ.get(name) for name in ("DISPLAY", "WAYLAND_DISPLAY"))
    if not has_display and "SDL_VIDEODRIVER" not in os.environ:
        os.environ["SDL_VIDEODRIVER"] = "offscreen"


def record_video() -> None:
    """Run rl_zoo3's ``record_video`` script, whose code lives under ``if __name__ == "__main__"``."""
    use_offscreen_video_without_display()
    runpy.run_module("rl_zoo3.record_video", run_name="__main__")


COMMANDS: dict[str, Callable[[], None]] = {"train": train, "enjoy": enjoy, "record_video": record_video}
USAGE = f"usage: {PROG} {{{','.join(COMMANDS)}}} [rl_zoo3 arguments ...]"


def main(argv: Sequence[str] | None = None) -> None:
    """Register ``adherence_dqn`` and run the rl_zoo3 command named by the first argument.

    :param argv: the command and its rl_zoo3 arguments (default: ``sys.argv[1:]``); the arguments after the
        command are passed to rl_zoo3 unchanged (``<command> -h`` shows rl_zoo3's own help)
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help"):
        print(f"{USAGE}\n\n{__doc__}")
        return
    if not argv or argv[0] not in COMMANDS:
        problem = "missing command" if not argv else f"unknown command {argv[0]!r}"
        print(f"{USAGE}\n{PROG}: error: {problem}, choose from {', '.join(COMMANDS)}", file=sys.stderr)
        raise SystemExit(2)
    command, zoo_args = argv[0], argv[1:]
    register_with_rl_zoo3()
    # rl_zoo3's parsers read sys.argv; the program name makes their usage lines show this launcher.
    sys.argv = [f"{PROG} {command}", *zoo_args]
    try:
        COMMANDS[command]()
    except ZooConfigError as error:
        print(f"{PROG} {command}: error: {error}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
