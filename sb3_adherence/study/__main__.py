"""``python -m sb3_adherence.study serve --study study.yml | --example [--host] [--port] [--log-dir DIR]``."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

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
    args = parser.parse_args(argv)
    from sb3_adherence.study.logs import check_log_dir
    from sb3_adherence.study.spec import StudySpec, StudySpecError

    if args.command == "fit":
        from sb3_adherence.study.fit import fit_report

        print(fit_report(args.log_dir))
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


if __name__ == "__main__":
    sys.exit(main())
