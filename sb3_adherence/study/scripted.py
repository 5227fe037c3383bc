"""A scripted participant played in-process through the server's own session code, without a browser.

:func:`play_session` runs a :class:`~.server.Session` (the code that serves a browser) against an in-process page:
each message the session sends is answered as the page would, and every answer passes the server's own check
(:func:`~.server.parse_message`) before the session reads it. The session file is therefore the one a browser
session writes. The participant sees what the page shows (the scene's speed, which changes the road allows, the
recommendation) and nothing else; it follows the recommendation with probability ``theta(speed, recommendation)``,
otherwise it drives as the paper's driver (as the browser test's participants do): below :data:`SLOW_KMH` it
changes to a lane the road allows (either, 50/50, when both are), else it keeps.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_adherence.envs.lane_change.logic import KEEP, LEFT, RIGHT
from sb3_adherence.study.server import Session, parse_message
from sb3_adherence.study.spec import StudySpec

#: Below this speed [km/h] the scripted participant's own driving changes lanes where it can.
SLOW_KMH = 35.0
#: The reaction time the scripted participant reports [ms].
REACTION_MS = 500.0


@dataclass(frozen=True)
class ScriptedParticipant:
    """A participant whose compliance is ``theta(speed_kmh, recommendation)``; otherwise the paper's driver.

    :param code: the participant code
    :param theta: the probability of following a recommendation at a speed [km/h]
    :param seed: the seed of its draws
    """

    code: str
    theta: Callable[[float, int], float]
    seed: int = 0

    def act(self, message: dict[str, Any], rng: np.random.Generator) -> int:
        """The action for a ``scene`` message."""
        speed, recommendation = message["scene"]["ego_speed_kmh"], message["recommendation"]
        if recommendation is not None and rng.random() < self.theta(speed, recommendation):
            return int(recommendation)
        left, right = message["allowed"]
        if speed < SLOW_KMH and (left or right):
            return (LEFT if rng.random() < 0.5 else RIGHT) if left and right else (LEFT if left else RIGHT)
        return KEEP


class _InProcessPage:
    """The session's websocket: answers each message as the page (played by the participant) would."""

    def __init__(self, participant: ScriptedParticipant) -> None:
        self.participant, self.rng = participant, np.random.default_rng(participant.seed)
        self.session: Session | None = None

    def answer(self, message: dict[str, Any]) -> None:
        self.session.messages.put_nowait(parse_message(json.dumps(message)))

    async def send_text(self, text: str) -> None:
        message = json.loads(text)
        if message["type"] == "ready":
            self.answer({"type": "continue"})
        elif message["type"] == "scene":
            action = self.participant.act(message, self.rng)
            self.answer({"type": "action", "step": message["step"], "action": action, "reaction_ms": REACTION_MS})


def play_session(spec: StudySpec, log_dir: Path, participant: ScriptedParticipant) -> Path:
    """Play one whole session of ``spec`` as ``participant``; its log goes to ``log_dir`` as a browser's would.

    :param spec: the study (with ``pace.advance_on_key: true`` it runs as fast as the env steps; otherwise each
        decision waits its interval)
    :param log_dir: a log directory checked with :func:`~.logs.check_log_dir`
    :param participant: who plays
    :return: the session's log file
    """
    page = _InProcessPage(participant)
    session = Session(spec, log_dir, page)  # type: ignore[arg-type]  (the page stands in for the websocket)
    page.session = session
    page.answer({"type": "start", "participant": participant.code, "consent": True})

    async def run() -> None:
        try:
            await session.run()
        finally:
            session.log.close()

    asyncio.run(run())
    return session.log.path
