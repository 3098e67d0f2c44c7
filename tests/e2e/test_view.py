"""``isac view`` on a real group (issue 30): one group, one command, a real browser (headless Chromium).

The group is taught a 1, the view started, then "write one" is said while ``isac record`` records. Checked:
- without the token (or with a wrong one) the gate refuses every path, the viewer's program and the data alike,
  with its one line and nothing else; the browser given no token sees that line;
- with the token, Chromium opens the viewer (Rerun's web viewer behind the gate) and it reads the view's stream;
- what the browser is given (the gate's RRD stream, read back with Rerun's own reader) shows the arm moving,
  the marks laid on the surface and every agent of the group listed alive;
- the recording played by ``isac view FILE.mcap`` gives the same arm, marks and agents (those that spoke).

The screenshots are saved beside the test's files; ``ISAC_VIEW_SCREENSHOT=DIR`` copies them there (the README's).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from isac_arch.testing import patience, running_group

pytestmark = pytest.mark.slow

rerun = pytest.importorskip("rerun", reason="the view's extra is not installed: pip install 'isac-arch[view]'")
playwright_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
GROUP_PORT, VIEW_PORT, REPLAY_PORT = 7961, 7962, 7963
FAST = {"agents.actuator.params.pacing": "fast"}
from isac_arch.view._browser import BROWSER_ARGS  # noqa: E402  (WebGL on Mesa's llvmpipe, else SwiftShader)


def _start_view(*args: str, env: dict[str, str] | None = None) -> tuple[subprocess.Popen, str]:
    p = subprocess.Popen([sys.executable, "-m", "isac_arch.cli.main", "view", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL, env=env)
    url = p.stdout.readline().strip()
    assert url.startswith("http://127.0.0.1:"), (url, p.stderr.read() if p.poll() is not None else "")
    return p, url


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(30 * patience())
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(10)


def _get(url: str, cookie: str | None = None) -> tuple[int, bytes]:
    req = urllib.request.Request(url, headers={"Cookie": cookie} if cookie else {})
    try:
        with urllib.request.urlopen(req, timeout=30 * patience()) as r:
            return r.status, r.read(4096)
    except urllib.error.HTTPError as e:
        return e.code, e.read()


class _Tap:
    """The gate's stream as a browser gets it, into a file, on a thread of its own (ends with the view)."""

    def __init__(self, base: str, token: str, path: Path):
        self.path = path
        req = urllib.request.Request(f"{base}/live.rrd", headers={"Cookie": f"isac_view={token}"})
        self.resp = urllib.request.urlopen(req, timeout=60 * patience())
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        with open(self.path, "wb") as f:
            while True:
                try:
                    b = self.resp.read1(1 << 16)
                except (OSError, ValueError):
                    return
                if not b:
                    return
                f.write(b)
                f.flush()


def _read_rrd(path: Path) -> dict[str, list]:
    """entity path -> its record batches, as Rerun's reader reads the stream.

    The stream is a run of whole RRD files (each of the SDK's reads is one, header to footer, and the viewer reads
    them one after the other): cut at each file's 8-byte header, each read by Rerun's ``RrdReader``; a last one
    still being written is left out."""
    import tempfile

    from rerun.chunk import RrdReader

    data = path.read_bytes()
    head = data[:8]
    assert head.startswith(b"RRF2"), head
    starts = _find_all(data, head)
    out: dict[str, list] = {}
    whole = 0
    with tempfile.TemporaryDirectory() as d:
        seg = Path(d) / "seg.rrd"
        for a, b in zip(starts, [*starts[1:], len(data)]):
            seg.write_bytes(data[a:b])
            try:
                reader = RrdReader(seg)
                chunks = [c for store in reader.recordings() for c in reader.stream(store=store)]
            except RuntimeError:
                continue  # the file still being written (the last), or a cut inside a file's data
            whole += 1  # (a file of the blueprint alone holds no recording's chunks)
            for chunk in chunks:
                out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    assert whole >= 0.9 * (len(starts) - 1), f"{whole} of {len(starts)} files of the stream read"
    return out


def _find_all(data: bytes, head: bytes) -> list[int]:
    found, i = [], data.find(head)
    while i >= 0:
        found.append(i)
        i = data.find(head, i + 1)
    return found


def _column(batches: list, suffix: str) -> list:
    vals = []
    for b in batches:
        for name in b.schema.names:
            if name.endswith(suffix):
                # a text component comes as a list of one string per row
                vals += [v[0] if isinstance(v, list) and len(v) == 1 and isinstance(v[0], str) else v
                         for v in b.column(name).to_pylist() if v is not None]
    return vals


def _flat(x) -> list[float]:
    if isinstance(x, (list, tuple)):
        return [v for item in x for v in _flat(item)]
    return [float(x)]


def _check_what_is_shown(rrd: dict[str, list], agents: list[str], *, alive: bool) -> None:
    # the arm moved: its moving geoms (one entity) took many poses (the arm at rest sends none twice)
    assert "/world/arm" in rrd, sorted(rrd)[:40]
    poses = {tuple(np.round(_flat(v), 4)) for v in _column(rrd["/world/arm"], "Ellipsoids3D:centers")}
    assert len(poses) >= 10, f"the arm's links took {len(poses)} poses"
    # marks appeared on the surface, in the flat view and in 3-D (each run of ink its own entity): the 1's
    # stroke, tens of points
    flat = [k for k in rrd if k.startswith("/surface/") and "/marks/" in k]
    assert flat and any(k.startswith("/world/marks/") for k in rrd), sorted(rrd)
    points = max(len(_flat(v)) // 2 for k in flat for v in _column(rrd[k], "strips"))
    assert points >= 20, f"{points} points of marks"
    assert "/world/plan" in rrd and "/surface/plan" in rrd
    # the motion model's latent trajectory of the plan, as a time series: the 1's (two dimensions)
    z = [v for v in _column(rrd.get("/latent/1", []), "Scalars:scalars")]
    assert len(z) >= 10 and all(len(v) == 2 for v in z), (sorted(k for k in rrd if "latent" in k), z[:3])
    # every agent listed (alive, in a live view; having spoken, in a recording)
    docs = _column(rrd["/status/agents"], "text")
    last = docs[-1]
    for name in agents:
        row = next((ln for ln in last.splitlines() if ln.startswith(f"| {name} |")), None)
        assert row is not None, f"{name} is not listed:\n{last}"
        if alive:
            assert "| yes |" in row, row
    # the command and its answer
    said = " ".join(str(v) for v in _column(rrd.get("/log/commands", []), "text"))
    assert "write one" in said and "answer (ok)" in said, said[:500]


def _text(img: np.ndarray) -> str:
    """What tesseract reads in a screenshot, lower case, one space between words (a panel's icon may stick to
    its name: "@agents")."""
    import pytesseract

    return " ".join(pytesseract.image_to_string(img).lower().split())


def _screenshot(page, path: Path) -> np.ndarray:
    import base64

    import cv2

    cdp = page.context.new_cdp_session(page)  # Page.captureScreenshot: no wait for web fonts to load
    path.write_bytes(base64.b64decode(cdp.send("Page.captureScreenshot", {"format": "png"})["data"]))
    cdp.detach()
    return cv2.imread(str(path))


@pytest.mark.timeout(900)  # a browser with a software renderer on a loaded machine: a guard, not a measure
def test_the_view_shows_the_group_writing_to_the_token_holder_only_live_and_replayed(tmp_path):
    from isac_handwriting.strokes import load_characters

    one = next(d for d in load_characters() if d.label == "1")
    shots = tmp_path / "shots"
    shots.mkdir()
    with running_group(tmp_path / "group", overrides=FAST, port=GROUP_PORT) as g:
        g.cli("teach", "1", "--sample", one.id)
        agents = [a["name"] for a in g.ps()["agents"]]
        view, url = _start_view("--web-port", str(VIEW_PORT), "--config", str(g.config_path))
        rec = None
        try:
            base, token = url.split("/?token=")
            # refused without the token, or with another: the page, the viewer's program, the data
            for path in ("/", "/live.rrd", "/live.frames?from=0", "/re_viewer_bg.wasm", "/?token=" + "x" * len(token)):
                status, body = _get(base + path)
                assert status == 403 and body.decode().startswith("refused:"), (path, status, body[:200])
            status, _ = _get(base + "/live.rrd", cookie="isac_view=" + token[:-1] + "A")
            assert status == 403
            tap = _Tap(base, token, tmp_path / "live.rrd")
            rec = subprocess.Popen([sys.executable, "-m", "isac_arch.cli.main", "record", str(tmp_path / "w.mcap"),
                                    "--config", str(g.config_path)], stdout=subprocess.DEVNULL,
                                   stderr=subprocess.PIPE, text=True)
            assert "recording" in rec.stderr.readline()
            with playwright_api.sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
                try:
                    page = browser.new_page(viewport={"width": 1280, "height": 800})
                    page.goto(base + "/")
                    assert "refused:" in page.content()
                    refused = _screenshot(page, shots / "view-refused.png")
                    with page.expect_request(lambda r: "/live.frames?from=" in r.url, timeout=120e3 * patience()):
                        page.goto(url)  # the live page asks for the view's files (its script)
                    assert "token" not in page.url  # the token became the cookie
                    g.cli("say", "write one")
                    # the viewer drew the view's layout, which came in the stream through the gate (its panels'
                    # names, read back from the screenshot by tesseract), and the agents' table (a row's name)
                    panels = ("surface", "agents", "commands and answers", "angles", "actuator")
                    seen = [""]

                    def drawn() -> bool:
                        seen[0] = _text(_screenshot(page, shots / "view-live.png"))
                        return all(p in seen[0] for p in panels)

                    g.wait_until(drawn, 120, "the view's panels drawn")
                    took = page.evaluate("() => window.isacView")
                finally:
                    browser.close()
            assert not any(p in _text(refused) for p in panels), _text(refused)  # the refusal shows none of it
            assert took["files"] >= 1, took  # what the page handed to the viewer, through its channel
            _stop(rec)
            g.wait_until(lambda: _has_marks(tmp_path / "live.rrd"), 60, "marks in the view's stream")
            _check_what_is_shown(_read_rrd(tmp_path / "live.rrd"), agents, alive=True)
        finally:
            if rec is not None:
                _stop(rec)
            _stop(view)
    # the recording, played in the view (no group needed): the same arm, marks and agents
    replay, url = _start_view(str(tmp_path / "w.mcap"), "--web-port", str(REPLAY_PORT),
                              "--config", str(g.config_path))
    try:
        base, token = url.split("/?token=")
        req = urllib.request.Request(f"{base}/live.rrd", headers={"Cookie": f"isac_view={token}"})
        with urllib.request.urlopen(req, timeout=120 * patience()) as r:  # a replay's stream ends: it is whole
            (tmp_path / "replay.rrd").write_bytes(r.read())
        spoke = ["actuator", "encoder", "executive", "goal", "routine"]
        _check_what_is_shown(_read_rrd(tmp_path / "replay.rrd"), spoke, alive=False)
    finally:
        _stop(replay)
    out = os.environ.get("ISAC_VIEW_SCREENSHOT")
    if out:
        for f in shots.iterdir():
            shutil.copy(f, Path(out) / f.name)


def _has_marks(path: Path) -> bool:
    rrd = _read_rrd(path)
    return any(k.startswith("/surface/") and "/marks/" in k for k in rrd) and \
        any("answer" in str(t) for t in _column(rrd.get("/log/commands", []), "text"))
