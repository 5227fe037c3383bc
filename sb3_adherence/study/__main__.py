"""``python -m sb3_adherence.study serve | fit | export``.

- ``serve --study study.yml | --example [--host] [--port] [--log-dir DIR]``: serve a study to browsers;
- ``fit --log-dir DIR``: each participant's compliance fit, and the group's;
- ``export --log-dir DIR (--study study.yml | --example) [--minari-id ID] [--offline PATH]``: the logs as a Minari
  dataset (every complete episode of every block) and/or an OfflineDataset ``.npz`` (the episodes without advice).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import Any

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


def main(argv: list[str] | None = None) -> int:
    """Run the command line.

    :param argv: the arguments (default: ``sys.argv[1:]``)
    :return: the exit status
    """
    parser = argparse.ArgumentParser(prog="python -m sb3_adherence.study", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    serve = commands.add_parser("serve", help="serve a study to browsers")
    which = serve.add_mutually_exclusive_group(required=True)
    which.add_argument("--study", type=Path, help="the study file (YAML)")
    which.add_argument("--example", action="store_true", help="the built-in example study")
    serve.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument("--log-dir", type=Path, default=Path("logs/study"), help="where the session logs go")
    fit = commands.add_parser("fit", help="fit each participant's compliance from the logs")
    fit.add_argument("--log-dir", type=Path, required=True)
    export = commands.add_parser("export", help="export the logs to Minari and/or an OfflineDataset file")
    export.add_argument("--log-dir", type=Path, required=True)
    which = export.add_mutually_exclusive_group(required=True)
    which.add_argument("--study", type=Path, help="the study file the logs were made with (its env config)")
    which.add_argument("--example", action="store_true", help="the logs were made with the built-in example study")
    export.add_argument("--minari-id", help="write every complete episode as this new Minari dataset")
    export.add_argument("--offline", type=Path, help="write the episodes without advice as this OfflineDataset .npz")
    args = parser.parse_args(argv)
    from sb3_adherence.study.logs import check_log_dir
    from sb3_adherence.study.spec import StudySpec, StudySpecError

    if args.command == "fit":
        from sb3_adherence.study.fit import fit_report

        print(fit_report(args.log_dir))
        return 0
    if args.command == "export":
        if args.minari_id is None and args.offline is None:
            parser.error("export needs --minari-id ID and/or --offline PATH: say what to write.")
        try:
            spec = StudySpec.example() if args.example else StudySpec.load(args.study)
            print(export_logs(args.log_dir, spec, args.minari_id, args.offline))
        except (StudySpecError, ValueError) as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        return 0
    try:
        spec = StudySpec.example() if args.example else StudySpec.load(args.study)
        log_dir = check_log_dir(args.log_dir)
    except (StudySpecError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if args.host not in LOCAL_HOSTS:
        warnings.warn(
            f"--host {args.host} serves the study beyond this machine: anyone who reaches the port can take part. "
            "Put it behind a proxy with TLS and access control for an online study.",
            stacklevel=1,
        )
    import uvicorn

    from sb3_adherence.study.server import create_app

    print(f"Study {spec.study!r}: open http://{args.host}:{args.port}/ (logs in {log_dir})", flush=True)
    uvicorn.run(create_app(spec, log_dir), host=args.host, port=args.port, log_level="warning", ws="websockets-sansio")
    return 0


def export_logs(log_dir: Path, spec: Any, minari_id: str | None, offline: Path | None) -> str:
    """Export a study's logs (``export``); what was written, and which episodes were cut and left out.

    :param log_dir: the study's log folder
    :param spec: the study the logs were made with
    :param minari_id: the new Minari dataset's id, or None
    :param offline: the OfflineDataset file to write, or None
    :return: what was written
    :raises ValueError: if the folder holds no session log or no complete episode
    """
    import numpy as np

    from sb3_adherence.study.export import incomplete_episodes, to_minari, to_offline_dataset
    from sb3_adherence.study.fit import OwnPolicy, situation_cells
    from sb3_adherence.study.logs import log_files, read_logs

    if not log_files(log_dir):
        raise ValueError(f"--log-dir {str(log_dir)!r} holds no session log (session-*.jsonl): pass the study's logs.")
    decisions, episodes = read_logs(log_dir)
    if episodes.empty or decisions.empty:
        raise ValueError(f"The logs in {log_dir} hold no complete episode: nothing to export.")
    cut = incomplete_episodes(episodes)
    lines = [f"{len(episodes)} episodes in {log_dir}: {len(cut)} cut before their end (a crash or a closed tab; "
             "their decisions were never written, so they are not exported)"
             + (f": (session, episode) {list(cut)}" if cut else "")]  # fmt: skip
    if minari_id is not None:
        written = to_minari(decisions, episodes, minari_id, spec.env)
        lines.append(f"Minari dataset {minari_id}: {written.n_episodes} episodes, {written.dataset.total_steps} steps")
    if offline is not None:
        alone = decisions[decisions["recommendation"].isna()]
        own_policy = OwnPolicy.fit(situation_cells(alone), alone["action"].to_numpy(np.int64))
        dataset = to_offline_dataset(decisions, episodes, own_policy)
        dataset.save(offline)
        lines.append(f"OfflineDataset {offline}: {dataset.n_episodes} episodes without advice, {len(dataset)} steps")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
