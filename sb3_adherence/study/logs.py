"""The study's logs: one JSON-lines file per session, one record per line, appended and flushed per episode.

A session's file (``session-<id>.jsonl``, the id made by the server, never a name from the client) holds

- a ``session`` record: study, participant code, session id, the block order and the seed it was drawn with;
- an ``episode_start`` record, written and flushed when an episode starts;
- at the episode's end, its ``decision`` records (one per decision: participant, session, block, condition,
  episode seed, step, observation, the situation's fields, the recommendation or null, the person's action,
  whether a key was pressed, the reaction time in ms, the wall-clock timestamp in ms, the reward) and an
  ``episode_end`` record (the outcome, the return, the final observation), written together and flushed.

A crash or a closed tab therefore loses at most the current episode: its ``episode_start`` has no
``episode_end``, and :func:`read_logs` marks it ``incomplete``. :func:`read_logs` gives the flat tables (one row
per decision, one per episode) as pandas DataFrames.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

SESSION, EPISODE_START, DECISION, EPISODE_END = "session", "episode_start", "decision", "episode_end"
COMPLETE, INCOMPLETE = "complete", "incomplete"


def check_log_dir(log_dir: str | Path) -> Path:
    """The log directory, created if missing, or a clear error if it cannot be written (checked at start).

    :param log_dir: the directory
    :return: its path
    :raises ValueError: if it is not a writable directory
    """
    path = Path(log_dir)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as error:
        raise ValueError(f"--log-dir {str(path)!r} is not a writable directory ({error}): pass another one.") from error
    return path


class SessionLog:
    """The log file of one session, written as the module docstring says.

    :param log_dir: the checked log directory
    :param session: the session's id (made by the server)
    :param header: the session record's fields (study, participant, block order, order seed, ...)
    """

    def __init__(self, log_dir: Path, session: str, header: dict[str, Any]) -> None:
        self.path = log_dir / f"session-{session}.jsonl"
        self._file: IO[str] = open(self.path, "x", encoding="utf-8")  # noqa: SIM115 (open for the session)
        self._decisions: list[dict[str, Any]] = []
        self._write([{"record": SESSION, "session": session, **header}])

    def start_episode(self, fields: dict[str, Any]) -> None:
        """Write the episode's start (flushed): a crash from here on leaves it incomplete."""
        self._decisions = []
        self._write([{"record": EPISODE_START, **fields}])

    def add_decision(self, row: dict[str, Any]) -> None:
        """Keep one decision until the episode ends."""
        self._decisions.append({"record": DECISION, **row})

    def end_episode(self, fields: dict[str, Any]) -> None:
        """Write the episode's decisions and its end (flushed together)."""
        self._write([*self._decisions, {"record": EPISODE_END, **fields}])
        self._decisions = []

    def close(self) -> None:
        """Close the file; decisions of an unfinished episode are not written (it stays incomplete)."""
        self._file.close()

    def _write(self, records: Iterable[dict[str, Any]]) -> None:
        self._file.write("".join(json.dumps(record, allow_nan=False) + "\n" for record in records))
        self._file.flush()
        os.fsync(self._file.fileno())


def log_files(log_dir: str | Path) -> list[Path]:
    """The session files in a log directory, sorted."""
    return sorted(Path(log_dir).glob("session-*.jsonl"))


def read_records(paths: Iterable[str | Path]) -> list[dict[str, Any]]:
    """Every record of the given session files (a last line cut by a crash is skipped).

    :param paths: session files
    :return: the records, file by file
    """
    records = []
    for path in paths:
        for line in Path(path).read_text(encoding="utf-8").splitlines():
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                continue  # only a write cut by a crash leaves a partial line
    return records


def read_logs(source: str | Path | Iterable[str | Path]) -> tuple[Any, Any]:
    """The flat tables of a study's logs.

    :param source: a log directory, or session files
    :return: (decisions, episodes) DataFrames: one row per decision of a complete episode (``observation`` a
        list column), one row per started episode with ``status`` ``complete`` or ``incomplete`` and its outcome
    """
    import pandas as pd

    paths = log_files(source) if isinstance(source, (str, Path)) else list(source)
    records = read_records(paths)
    sessions = {r["session"]: r for r in records if r["record"] == SESSION}
    keys = ["session", "episode"]
    starts = pd.DataFrame([r for r in records if r["record"] == EPISODE_START])
    if starts.empty:
        return pd.DataFrame(), pd.DataFrame()
    ends = pd.DataFrame([r for r in records if r["record"] == EPISODE_END])
    ends = ends.drop(columns=["record"]) if not ends.empty else pd.DataFrame(columns=[*keys, "outcome"])
    episodes = starts.drop(columns=["record"]).merge(ends[[c for c in ends if c not in starts or c in keys]], on=keys,
                                                     how="left")  # fmt: skip
    episodes["status"] = episodes["outcome"].notna().map({True: COMPLETE, False: INCOMPLETE})
    episodes["participant"] = episodes["session"].map(lambda s: sessions[s]["participant"])
    decisions = pd.DataFrame([r for r in records if r["record"] == DECISION])
    if not decisions.empty:
        decisions = decisions.drop(columns=["record"])
    return decisions, episodes
