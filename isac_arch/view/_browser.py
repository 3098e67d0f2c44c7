"""What a browser shows of a live view, measured in headless Chromium (the view's bench: :mod:`._bench`).

:func:`watch` opens the view's URL in Chromium (Debian's ``chromium``, driven by Playwright), waits until the
viewer has taken the view's first files, then for ``seconds`` records what Chromium's compositor draws: its
screencast frames (CDP ``Page.startScreencast``, each with the time it was drawn) and the page's own frame count
(``requestAnimationFrame``). Read back from the frames:

- the frames a second the page was drawn at, two ways (screencast frames; animation frames);
- the viewer's time cursor (the time panel's clock, read by tesseract in a screenshot taken every ~4 s) against
  the wall clock: a view that keeps taking data keeps its cursor advancing; and the latency the viewer says of
  its data at the top of its window;
- when new marks showed (the count of pixels of the marks' colour in the flat view of the surface grew), for
  :func:`marks_latency`.
"""

from __future__ import annotations

import base64
import re
import threading
import time
from typing import Any

import numpy as np

__all__ = ["BROWSER_ARGS", "VIEWPORT", "watch", "marks_latency", "cursor_time", "viewer_latency"]

#: Chromium's flags: no GPU here; WebGL through ANGLE on Mesa's llvmpipe (EGL), 1.5-6 times the frames of
#: ANGLE on SwiftShader (``--use-angle=swiftshader``) in the same runs (docs/view.md); where EGL cannot start,
#: Chromium falls back to SwiftShader by itself
BROWSER_ARGS = ["--no-sandbox", "--use-angle=gl-egl", "--ignore-gpu-blocklist"]
#: the page's size, px
VIEWPORT = (1280, 800)
#: the marks' colour in the view (the first layer's, :data:`._scene._MARK_COLOURS`), RGB, and how near a pixel is
MARK_RGB, MARK_NEAR = (20, 30, 120), 40
#: where the flat view of the surface is in the default layout, as fractions of the page (x0, y0, x1, y1)
SURFACE_BOX = (0.50, 0.07, 0.75, 0.60)
_RAF = ("(ms) => new Promise((done) => { let n = 0; const t0 = performance.now(); const f = () => { n += 1; "
        "if (performance.now() - t0 < ms) requestAnimationFrame(f); else done(n / ((performance.now() - t0) / 1e3)); };"
        " requestAnimationFrame(f); })")


def cursor_time(img: np.ndarray, wall: float) -> float | None:
    """The viewer's time cursor (s since the epoch) read from the time panel's clock at the bottom right of a
    page ``img`` (BGR), its date taken from ``wall``; None when tesseract reads no ``HH:MM:SS.fff``."""
    import cv2
    import pytesseract
    from datetime import datetime, timezone

    h, w = img.shape[:2]
    crop = cv2.resize(img[h - 30:h, int(0.8 * w):], None, fx=3, fy=3, interpolation=cv2.INTER_CUBIC)
    m = re.search(r"(\d\d):(\d\d):(\d\d)[.,](\d{1,6})", pytesseract.image_to_string(crop, config="--psm 7"))
    if not m:
        return None
    day = datetime.fromtimestamp(wall, timezone.utc)
    t = day.replace(hour=int(m[1]), minute=int(m[2]), second=int(m[3]), microsecond=0).timestamp()
    t += float("0." + m[4])
    return t - 86400 if t > wall + 43200 else t  # a cursor before midnight read just after it


def viewer_latency(img: np.ndarray) -> float | None:
    """The latency the viewer says of its data at the top of its window ("42.7 s latency"), s; None when
    tesseract reads none (the viewer shows it only when it is behind)."""
    import cv2
    import pytesseract

    w = img.shape[1]
    crop = cv2.resize(img[4:32, int(0.13 * w):int(0.30 * w)], None, fx=3, fy=3, interpolation=cv2.INTER_CUBIC)
    m = re.search(r"(\d+(?:[.,]\d+)?)\s*(ms|s)\s+latency", pytesseract.image_to_string(crop, config="--psm 7"))
    if not m:
        return None
    v = float(m[1].replace(",", "."))
    return v / 1e3 if m[2] == "ms" else v


def _mark_pixels(img: np.ndarray) -> int:
    h, w = img.shape[:2]
    x0, y0, x1, y1 = SURFACE_BOX
    box = img[int(y0 * h):int(y1 * h), int(x0 * w):int(x1 * w)].astype(np.int16)
    near = np.abs(box[:, :, ::-1] - np.array(MARK_RGB, np.int16)).max(axis=2) <= MARK_NEAR
    return int(near.sum())


def watch(url: str, *, seconds: float, during: Any = None, viewport: tuple[int, int] = VIEWPORT,
          args: list[str] | None = None, ready_s: float = 300.0) -> dict[str, Any]:
    """Open ``url`` (the view's, with its token) in headless Chromium and record ``seconds`` of what it draws,
    ``during(stop)`` running on a thread meanwhile (say, commands that move the arm) until the event ``stop`` is
    set, when the recording ends. Returns the figures (see the module's doc) and ``frames``: ``(wall time drawn,
    mark pixels)`` of each screencast frame."""
    import shutil

    import cv2
    from playwright.sync_api import sync_playwright

    out: dict[str, Any] = {"viewport": list(viewport), "args": list(args or BROWSER_ARGS)}
    frames: list[tuple[float, bytes]] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=shutil.which("chromium") or "/usr/bin/chromium",
                                     args=list(args or BROWSER_ARGS))
        try:
            page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
            t0 = time.time()
            page.goto(url)
            page.wait_for_function("() => window.isacView && window.isacView.files > 0", timeout=ready_s * 1e3)
            out["viewer_ready_s"] = time.time() - t0
            cdp = page.context.new_cdp_session(page)

            def on_frame(e: dict[str, Any]) -> None:
                frames.append((float(e["metadata"]["timestamp"]), base64.b64decode(e["data"])))
                cdp.send("Page.screencastFrameAck", {"sessionId": e["sessionId"]})

            cdp.on("Page.screencastFrame", on_frame)
            stop = threading.Event()
            worker = threading.Thread(target=during, args=(stop,), daemon=True) if during is not None else None
            if worker is not None:
                worker.start()
            t_start = time.time()
            cdp.send("Page.startScreencast", {"format": "jpeg", "quality": 85, "everyNthFrame": 1})
            raf, shots = [], []
            while time.time() - t_start < seconds:  # the page's animation frames in 2 s windows, then a PNG
                raf.append(float(page.evaluate(_RAF, 2000)))
                png = base64.b64decode(cdp.send("Page.captureScreenshot", {"format": "png"})["data"])
                shots.append((time.time(), png))
            cdp.send("Page.stopScreencast")
            t_end = time.time()
            stop.set()
            out["took"] = page.evaluate("() => window.isacView")
            cdp.detach()
            if worker is not None:
                worker.join(timeout=600)
        finally:
            browser.close()
    out["seconds"] = t_end - t_start
    out["raf_fps"] = float(np.median(raf)) if raf else float("nan")
    out["screencast_fps"] = len(frames) / out["seconds"]
    decoded = [(t, cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR)) for t, b in frames]
    out["frames"] = [(t, _mark_pixels(img)) for t, img in decoded]
    # the cursor, from the screenshots (PNG: tesseract read the screencast's JPEG clock too rarely)
    cursor, latency = [], []
    for t, png in shots:
        img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        c, lat = cursor_time(img, t), viewer_latency(img)
        if c is not None:
            cursor.append((t, c))
        if lat is not None:
            latency.append((t, lat))
    out["cursor"], out["viewer_latency"], out["screenshots"] = cursor, latency, len(shots)
    if shots:
        out["last_frame"] = cv2.imdecode(np.frombuffer(shots[-1][1], np.uint8), cv2.IMREAD_COLOR)
    return out


def marks_latency(frames: list[tuple[float, int]], stamps: list[float]) -> list[float]:
    """For each stamp of marks (s since the epoch: when the marks left the actuator), the time until the first frame
    after it that shows more marks' pixels than the last frame before it (s); a stamp whose marks never showed
    more pixels in the frames recorded is left out."""
    out = []
    ts = np.array([t for t, _ in frames])
    px = np.array([n for _, n in frames])
    for s in stamps:
        k = int(np.searchsorted(ts, s))
        if k == 0 or k >= len(ts):
            continue
        later = np.flatnonzero(px[k:] > px[k - 1])
        if later.size:
            out.append(float(ts[k + later[0]] - s))
    return out
