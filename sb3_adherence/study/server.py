"""The study server: an ASGI app (Starlette) that serves the page and runs one session per websocket.

The server drives each session: it steps the env at the study's pace, sends the page each decision's scene and
recommendation, and takes the person's key presses. Every message from the page is checked against
:data:`MESSAGES` (exact keys, types, ranges); a malformed or unknown one closes the connection with an error and
writes nothing. Nothing the page sends becomes a file name: each session's log is named by an id the server makes.
"""

from __future__ import annotations

import asyncio
import json
import math
import secrets
import time
import uuid
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from starlette.applications import Starlette
from starlette.responses import HTMLResponse, JSONResponse
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from sb3_adherence.envs.lane_change.logic import KEEP, N_ACTIONS
from sb3_adherence.study.driving import PersonDrivenEnv, road, scene, situation
from sb3_adherence.study.logs import SessionLog
from sb3_adherence.study.recommenders import make_advise
from sb3_adherence.study.spec import CODE_PATTERN, StudySpec

#: The action when no key is pressed within a decision's interval.
NO_KEY_ACTION = KEEP
MAX_MESSAGE_BYTES = 1024
MAX_REACTION_MS = 3_600_000
#: The keys of each message type the page may send, with their checks.
MESSAGES: dict[str, dict[str, str]] = {
    "start": {"participant": "code", "consent": "true"},
    "continue": {},
    "action": {"step": "step", "action": "action", "reaction_ms": "milliseconds"},
    "pause": {},
    "resume": {},
}
#: The policy-violation close code of the websocket protocol (RFC 6455).
POLICY_VIOLATION = 1008


class ProtocolError(ValueError):
    """A message from the page is malformed or unknown."""


def parse_message(text: Any) -> dict[str, Any]:
    """A checked message from the page, or a ProtocolError saying what is wrong with it.

    :param text: the websocket message (a JSON object as text)
    :return: the message
    """
    if not isinstance(text, str) or len(text.encode()) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"a message must be a JSON text of at most {MAX_MESSAGE_BYTES} bytes")
    try:
        message = json.loads(text)
    except json.JSONDecodeError as error:
        raise ProtocolError(f"not JSON: {error}") from None
    if not isinstance(message, dict) or message.get("type") not in MESSAGES:
        raise ProtocolError(f"a message must be an object whose 'type' is one of {sorted(MESSAGES)}")
    fields = MESSAGES[message["type"]]
    if set(message) != {"type", *fields}:
        raise ProtocolError(f"a {message['type']!r} message has exactly the keys {sorted(['type', *fields])}")
    for key, check in fields.items():
        if not _valid(message[key], check):
            raise ProtocolError(f"bad {key!r} in a {message['type']!r} message: {message[key]!r}")
    return message


def _valid(value: Any, check: str) -> bool:
    if check == "code":
        return isinstance(value, str) and bool(CODE_PATTERN.match(value))
    if check == "true":
        return value is True
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if check == "step":
        return isinstance(value, int) and number and 0 <= value < 10**6
    if check == "action":
        return isinstance(value, int) and number and 0 <= value < N_ACTIONS
    return number and math.isfinite(value) and 0 <= value <= MAX_REACTION_MS


@dataclass
class Decision:
    """What the person chose at a decision: the action, whether a key was pressed, the reaction time [ms]."""

    action: int = NO_KEY_ACTION
    key_pressed: bool = False
    reaction_ms: float | None = None


class Session:
    """One participant's session over a websocket: the blocks in the drawn order, each episode to its end.

    :param spec: the study
    :param log_dir: the checked log directory
    :param websocket: the connection
    """

    def __init__(self, spec: StudySpec, log_dir: Path, websocket: WebSocket) -> None:
        self.spec, self.log_dir, self.websocket = spec, log_dir, websocket
        self.messages: asyncio.Queue[dict[str, Any]] = asyncio.Queue()
        self.id = uuid.uuid4().hex
        self.log: SessionLog | None = None

    async def send(self, message: dict[str, Any]) -> None:
        """Send a message to the page."""
        await self.websocket.send_text(json.dumps(message))

    async def next_message(self, *types: str, timeout: float | None = None) -> dict[str, Any] | None:
        """The next message of one of ``types`` (others are dropped), or None after ``timeout`` seconds."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                return None
            try:
                message = await asyncio.wait_for(self.messages.get(), remaining)
            except TimeoutError:
                return None
            if message["type"] in types:
                return message

    async def run(self) -> None:
        """The session: the start message, then every block's episodes, then ``done``."""
        start = await self.next_message("start")
        spec = self.spec
        order_seed = secrets.randbits(32)
        order = np.random.default_rng(order_seed).permutation(len(spec.blocks)) if spec.randomize_block_order else (
            np.arange(len(spec.blocks)))  # fmt: skip
        blocks = [spec.blocks[i] for i in order.tolist()]
        header = {"study": spec.study, "participant": start["participant"], "order_seed": order_seed,
                  "block_order": [block.name for block in blocks], "started_ms": _now_ms()}  # fmt: skip
        self.log = SessionLog(self.log_dir, self.id, header)
        env = PersonDrivenEnv(spec.env)
        await self.send({"type": "session", "session": self.id, "road": road(spec.env), "blocks": len(blocks),
                         "decision_seconds": spec.pace.decision_seconds, "advance_on_key": spec.pace.advance_on_key})
        episode = 0
        for block_index, block in enumerate(blocks):
            advise = make_advise(block.advice)
            for episode_in_block, seed in enumerate(block.seeds):
                await self.send({"type": "ready", "block": block.name, "block_index": block_index,
                                 "episode_in_block": episode_in_block, "episodes_in_block": len(block.seeds),
                                 "advice": block.advice.kind != "none"})  # fmt: skip
                await self.next_message("continue")
                fields = {"session": self.id, "participant": start["participant"], "study": spec.study,
                          "block": block.name, "condition": block.advice.condition, "episode": episode,
                          "episode_seed": seed}  # fmt: skip
                await self.drive(env, advise, fields)
                episode += 1
        await self.send({"type": "done"})

    async def drive(self, env: PersonDrivenEnv, advise: Any, fields: dict[str, Any]) -> None:
        """One episode: a decision per step until it ends, logged as :mod:`~.logs` says."""
        observation, _ = env.reset(seed=fields["episode_seed"])
        self.log.start_episode({**fields, "started_ms": _now_ms()})
        total, step, done = 0.0, 0, False
        while not done:
            recommendation, where = advise(env, observation), situation(env)
            shown_ms = _now_ms()
            decision = await self.decide(step, env, recommendation, where)
            next_observation, reward, terminated, truncated, info = env.step(decision.action)
            self.log.add_decision({**fields, "step": step, "observation": observation.tolist(), **where,
                                   "recommendation": recommendation, "action": decision.action,
                                   "applied_action": int(info["applied_action"]), "key_pressed": decision.key_pressed,
                                   "reaction_ms": decision.reaction_ms, "shown_ms": shown_ms,
                                   "timestamp_ms": _now_ms(), "reward": float(reward)})  # fmt: skip
            total, step, observation = total + float(reward), step + 1, next_observation
            done = terminated or truncated
        travel_time = float(info["travel_time"])
        outcome = {"outcome": "terminated" if terminated else "truncated", "return": total, "steps": step,
                   "crashed": bool(info["crashed"]), "reached_stop_line": bool(info["reached_stop_line"]),
                   "travel_time": None if math.isnan(travel_time) else travel_time,
                   "final_observation": observation.tolist(), **{f"final_{k}": v for k, v in situation(env).items()}}
        self.log.end_episode({**fields, **outcome, "ended_ms": _now_ms()})
        await self.send({"type": "episode_end", "return": round(total, 2), "crashed": outcome["crashed"],
                         "reached_stop_line": outcome["reached_stop_line"], "travel_time": outcome["travel_time"],
                         "scene": scene(env)})  # fmt: skip

    async def decide(self, step: int, env: PersonDrivenEnv, recommendation: int | None, where: dict) -> Decision:
        """Show the decision's scene and take the person's key presses until its interval is over.

        The last key pressed within the interval counts (the first ends it when ``advance_on_key``); without one
        the car keeps its lane. A pause stops the clock; resuming shows the scene again with a full interval.
        """
        pace = self.spec.pace
        while True:
            decision = Decision()
            await self.send({"type": "scene", "step": step, "scene": scene(env), "recommendation": recommendation,
                             "allowed": [where["allowed_left"], where["allowed_right"]],
                             "interval_ms": round(1000 * pace.decision_seconds)})  # fmt: skip
            deadline = time.monotonic() + pace.decision_seconds
            paused = False
            while (remaining := deadline - time.monotonic()) > 0:
                message = await self.next_message("action", "pause", timeout=remaining)
                if message is None:
                    break
                if message["type"] == "pause":
                    paused = True
                    break
                if message["step"] == step:
                    decision = Decision(message["action"], True, float(message["reaction_ms"]))
                    if pace.advance_on_key:
                        break
            if not paused:
                return decision
            await self.send({"type": "paused"})
            await self.next_message("resume")


def _now_ms() -> int:
    return time.time_ns() // 1_000_000


def _page() -> str:
    return resources.files("sb3_adherence.study").joinpath("static", "index.html").read_text(encoding="utf-8")


def create_app(spec: StudySpec, log_dir: Path) -> Starlette:
    """The ASGI app of a study.

    :param spec: the study
    :param log_dir: a log directory already checked with :func:`~.logs.check_log_dir`
    :return: the app (serve it with uvicorn)
    """
    page = _page()
    about = {"study": spec.study, "consent": spec.consent, "instructions": spec.instructions,
             "no_key": "If you press no key before the decision's time is up, the car keeps its lane.",
             "decision_seconds": spec.pace.decision_seconds}  # fmt: skip

    async def index(request: Any) -> HTMLResponse:
        return HTMLResponse(page)

    async def study(request: Any) -> JSONResponse:
        return JSONResponse(about)

    async def websocket_session(websocket: WebSocket) -> None:
        await websocket.accept()
        session = Session(spec, log_dir, websocket)
        runner = asyncio.create_task(session.run())
        try:
            while not runner.done():
                receive = asyncio.create_task(websocket.receive_text())
                await asyncio.wait({receive, runner}, return_when=asyncio.FIRST_COMPLETED)
                if not receive.done():
                    receive.cancel()
                    break
                session.messages.put_nowait(parse_message(receive.result()))
            await runner  # raises what the session raised
            await websocket.close()
        except ProtocolError as error:
            runner.cancel()
            await websocket.close(POLICY_VIOLATION, f"malformed message: {error}"[:120])
        except WebSocketDisconnect:
            runner.cancel()
        finally:
            if session.log is not None:
                session.log.close()

    static = StaticFiles(packages=[("sb3_adherence.study", "static")])
    routes = [Route("/", index), Route("/api/study", study), WebSocketRoute("/ws", websocket_session),
              Mount("/static", static, name="static")]  # fmt: skip
    return Starlette(routes=routes)
