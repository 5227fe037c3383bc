r"""Run rl_zoo3 with AdherenceDQN registered as ``adherence_dqn``.

rl_zoo3 has no plugin mechanism: its scripts read the dicts ``rl_zoo3.utils.ALGOS`` and
``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER`` / ``HYPERPARAMS_CONVERTER``, and fix ``--algo``'s choices when they
parse the command line. This launcher adds the entries in place, then calls rl_zoo3's own entry point with the rest
of the command line unchanged::

    python -m sb3_adherence.zoo train --algo adherence_dqn --env LaneChange-v0 \
        -conf zoo_configs/paper/adherence_dqn.yml -tb logs/tb
    python -m sb3_adherence.zoo enjoy --algo adherence_dqn --env LaneChange-v0 -f logs
    python -m sb3_adherence.zoo record_video --algo adherence_dqn --env LaneChange-v0 -f logs -n 300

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

import rl_zoo3.hyperparams_opt
import rl_zoo3.utils
from rl_zoo3.enjoy import enjoy
from rl_zoo3.train import train

from sb3_adherence.adherence_dqn.adherence_dqn import AdherenceDQN
from sb3_adherence.hyperparams import convert_adherence_dqn_params, sample_adherence_dqn_params

ALGO_NAME = "adherence_dqn"
PROG = "python -m sb3_adherence.zoo"


def register_with_rl_zoo3() -> None:
    """Add ``adherence_dqn`` to rl_zoo3's algorithm, sampler and converter registries (idempotent)."""
    rl_zoo3.utils.ALGOS[ALGO_NAME] = AdherenceDQN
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
    COMMANDS[command]()


if __name__ == "__main__":
    main()
