"""The study in a real browser: headless Debian chromium (Playwright) plays whole sessions as scripted participants.

One participant follows advice with probability 0.7 and otherwise drives as the paper's driver; one follows it
with a probability that depends on the situation. The fit of their logs must recover 0.7 inside its 95 % CI and
prefer the contextual model for the second. A server killed mid-episode keeps the completed episodes and the cut
one is marked incomplete; a malformed message writes nothing. The screenshots in docs/_static/study/ come from here:

    STUDY_SCREENSHOTS=docs/_static/study python -m pytest -p no:xdist tests/test_study_browser.py
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from sb3_adherence.study.fit import fit_compliance
from sb3_adherence.study.logs import log_files, read_logs

CHROMIUM = Path("/usr/bin/chromium")
ROOT = Path(__file__).resolve().parents[1]
# The docs' screenshots are taken anew with STUDY_SCREENSHOTS=docs/_static/study; otherwise they go to a temporary
# folder, so that a test run leaves the repository as it was.
SCREENSHOTS = Path(os.environ.get("STUDY_SCREENSHOTS") or tempfile.mkdtemp(prefix="study_screenshots_"))
# In CI (.ci/run installs chromium) a missing browser fails the test instead of skipping it.
pytestmark = pytest.mark.skipif(
    not CHROMIUM.exists() and not os.environ.get("CI"), reason="needs Debian's chromium (.ci/run installs it)"
)

STUDY = """
study: browser-test
consent: "Test consent: we record your code and your keys."
instructions: "Test instructions: arrows to drive."
randomize_block_order: true
pace: {decision_seconds: 6.0, advance_on_key: true}
blocks:
  - {name: alone, advice: none, episodes: 8, first_seed: 100}
  - {name: left, advice: {rule: constant_left}, episodes: 5, first_seed: 200}
  - {name: merge, advice: {rule: leave_merge_lane_early}, episodes: 5, first_seed: 300}
"""

# A scripted participant in the page: it hears each scene the page shows and presses a key (a keydown event the
# page's own handler takes). Its draws depend on the participant, the block, the episode and the step only, so a
# session plays the same whatever block order the server draws. THETA(scene, message) is its probability of
# following; HOLD(episode, message), when given, makes it stop pressing keys (to take a screenshot, or to be cut).
PARTICIPANT = """
(() => {
  const hash = (text) => {  // FNV-1a, as a number in [0, 1)
    let h = 2166136261;
    for (const c of text) { h ^= c.charCodeAt(0); h = Math.imul(h, 16777619); }
    return (h >>> 0) / 4294967296;
  };
  const press = (key) => document.dispatchEvent(new KeyboardEvent("keydown", { key }));
  const KEY = ["ArrowLeft", "ArrowUp", "ArrowRight"];
  let episode = 0, where = "";
  window.scripted = { held: false, steps: 0 };
  document.addEventListener("study:ready", (event) => {
    episode += 1;
    where = `${event.detail.block}/${event.detail.episode_in_block}`;
    setTimeout(() => press(" "), 0);
  });
  document.addEventListener("study:scene", (event) => {
    const m = event.detail, s = m.scene;
    window.scripted.steps += 1;
    if (HOLD !== null && HOLD(episode, m)) { window.scripted.held = true; return; }
    const draw = (k) => hash(`${NAME}/${where}/${m.step}/${k}`);
    let action;
    if (m.recommendation !== null && draw("comply") < THETA(s, m)) action = m.recommendation;
    else if (s.ego_speed_kmh < 35 && (m.allowed[0] || m.allowed[1]))  // the paper's driver: change when slow
      action = m.allowed[0] && m.allowed[1] ? (draw("side") < 0.5 ? 0 : 2) : (m.allowed[0] ? 0 : 2);
    else action = 1;
    press(KEY[action]);
  });
})();
"""


def participant_script(name: str, theta: str, hold: str) -> str:
    return f"const NAME = {json.dumps(name)}; const THETA = {theta}; const HOLD = {hold};" + PARTICIPANT


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    folder = tmp_path_factory.mktemp("study")
    (folder / "study.yml").write_text(STUDY)
    port, log_dir = free_port(), folder / "logs"
    command = [sys.executable, "-m", "sb3_adherence.study", "serve", "--study", str(folder / "study.yml"),
               "--port", str(port), "--log-dir", str(log_dir)]  # fmt: skip
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            time.sleep(0.1)
    else:
        process.kill()
        pytest.fail(f"the study server did not start: {process.communicate()[0]}")
    yield {"url": f"http://127.0.0.1:{port}", "ws": f"ws://127.0.0.1:{port}/ws", "logs": log_dir, "process": process}
    process.kill()
    process.wait()


@pytest.fixture(scope="module")
def browser():
    playwright_api = pytest.importorskip("playwright.sync_api")
    with playwright_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
        yield browser
        browser.close()


def play(browser, server, name: str, theta: str, hold: str = "null", screenshots: bool = False):
    page = browser.new_page(viewport={"width": 1200, "height": 380})
    page.add_init_script(participant_script(name, theta, hold))
    page.goto(f"{server['url']}/?participant={name}")
    page.wait_for_function("document.getElementById('consent-text').textContent.length > 0")
    assert "Test consent" in page.inner_text("#consent-text")
    if screenshots:
        page.screenshot(path=SCREENSHOTS / "consent.png")
    page.click("#agree")
    assert "keeps its lane" in page.inner_text("#no-key-text")  # what happens without a key, said on the page
    if screenshots:
        page.screenshot(path=SCREENSHOTS / "instructions.png")
    page.click("#start")
    return page


def test_a_malformed_message_writes_nothing(server):
    before = set(log_files(server["logs"]))
    with connect(server["ws"]) as ws:
        ws.send(json.dumps({"type": "start", "participant": "../../etc/passwd", "consent": True}))
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=10)
    assert closed.value.rcvd.code == 1008 and set(log_files(server["logs"])) == before
    with connect(server["ws"]) as ws:
        ws.send(json.dumps({"type": "start", "participant": "PBAD", "consent": True}))
        while json.loads(ws.recv(timeout=10))["type"] != "ready":
            pass
        ws.send(json.dumps({"type": "continue"}))
        assert json.loads(ws.recv(timeout=10))["type"] == "scene"
        (path,) = set(log_files(server["logs"])) - before
        written = path.read_bytes()
        ws.send(json.dumps({"type": "action", "step": 0, "action": 7, "reaction_ms": 10}))
        with pytest.raises(ConnectionClosed) as closed:
            while True:
                ws.recv(timeout=10)
    assert closed.value.rcvd.code == 1008 and "action" in closed.value.rcvd.reason
    time.sleep(0.2)
    assert path.read_bytes() == written


# Runs after the malformed-message test (pytest keeps a file's order): it kills the server.
def test_scripted_participants_fit_and_a_killed_server(browser, server):
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    # Follows with probability 0.7; otherwise the paper's driver.
    page = play(browser, server, "P070", "() => 0.7", screenshots=True)
    page.wait_for_selector("#done-screen:not(.hidden)", timeout=120_000)
    page.close()
    # Follows readily when slow, rarely at speed.
    page = play(browser, server, "PCTX", "(s) => (s.ego_speed_kmh < 30 ? 0.9 : 0.2)")
    page.wait_for_selector("#done-screen:not(.hidden)", timeout=120_000)
    page.close()

    decisions, episodes = read_logs(server["logs"])
    episodes = episodes[episodes["participant"].isin(["P070", "PCTX"])]
    assert set(episodes["status"]) == {"complete"} and len(episodes) == 2 * 18
    constant = fit_compliance(decisions[decisions["participant"] == "P070"])
    contextual = fit_compliance(decisions[decisions["participant"] == "PCTX"])
    print(f"\nP070: {constant.summary()}\nPCTX: {contextual.summary()}")
    assert constant.theta_ci[0] <= 0.7 <= constant.theta_ci[1]
    assert constant.n_informative >= 150
    assert contextual.prefers_contextual and contextual.likelihood_ratio > constant.likelihood_ratio

    # A screenshot of a decision with advice: the participant holds its key at the first advice it sees.
    page = play(browser, server, "PSHOT", "() => 1", hold="(episode, m) => m.recommendation !== null && m.step >= 3")
    page.wait_for_function("window.scripted.held", timeout=60_000)
    page.screenshot(path=SCREENSHOTS / "drive_advice.png")
    steps = page.evaluate("window.scripted.steps")
    page.keyboard.press("ArrowRight")  # a real key press: the self-paced server steps at once
    page.wait_for_function(f"window.scripted.steps > {steps}", timeout=10_000)
    page.close()  # a closed tab: that episode stays incomplete

    # Killed mid-episode: the participant holds at step 5 of its third episode while the server waits for it.
    files_before = set(log_files(server["logs"]))
    page = play(browser, server, "PKILL", "() => 0.7", hold="(episode, m) => episode === 3 && m.step === 5")
    page.wait_for_function("window.scripted.held", timeout=60_000)
    server["process"].send_signal(signal.SIGKILL)
    server["process"].wait()
    page.close()
    (killed,) = set(log_files(server["logs"])) - files_before
    _, episodes = read_logs([killed])
    assert episodes["status"].tolist() == ["complete", "complete", "incomplete"]
    decisions, _ = read_logs([killed])
    assert sorted(decisions["episode"].unique()) == [0, 1]
