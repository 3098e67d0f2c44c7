"""The gate in front of the viewer: an aiohttp server that admits only the holder of the view's token.

Rerun's web viewer server has no access control of its own, so it listens on a loopback port that only this gate
uses (it serves the viewer's program, no data), and the browser talks to the gate alone. The data never pass
through Rerun's server: the gate itself serves the recording as one Rerun stream (``/live.rrd``, an RRD byte
stream that the viewer reads as it grows: :class:`RrdStream`): a live view's keeps what is static and a rolling
window of the data (from a snapshot of the view's state), which is what a browser that comes is handed first,
then what comes; a replay's keeps its whole file. The
first request carries the token (``/?token=...``, the URL ``isac view`` prints); the gate answers it with an
HttpOnly, SameSite=Strict cookie holding the token and a redirect to the viewer, and from then on admits each
request by the cookie. A request without a valid token or cookie is refused with 403 and nothing else: no viewer,
no data.

A replay's viewer is opened on ``/live.rrd`` (``/?url=``): the viewer plays a stream read over HTTP from its
start, as a recording. A live view's document is given a script (:data:`LIVE_SCRIPT`, added to the viewer's
``index.html`` as it passes through) that reads ``/live.frames`` (the same RRD files, each after its length) and
hands each file to the viewer through its JavaScript channel (``WebHandle.open_channel`` /
``send_rrd_to_channel``): a source the viewer *follows*, its time cursor on the newest data. (Opened by URL, the
viewer played the live stream at 1x from its start, never more than 0.1 s of data a frame: at the 1 frame a
second of a software renderer on a loaded machine, the view fell further behind the arm each second, which
looked like a view that had stopped taking data.)

(Rerun's gRPC relay, the SDK's own way to serve a live viewer, was tried first: behind the gate and without it,
on this loaded 2-core machine the web viewer showed 8-13 s of data and then nothing more, the relay saying its
sender was blocked; the RRD stream over HTTP kept up. See docs/view.md.)
"""

from __future__ import annotations

import asyncio
import hmac
import threading
from typing import Any
from urllib.parse import quote

__all__ = ["Gate", "RrdStream", "COOKIE", "REFUSED", "STREAM_PATH", "FRAMES_PATH", "LIVE_SCRIPT"]

#: where the gate serves the recording: one RRD byte stream (a run of whole RRD files)
STREAM_PATH = "/live.rrd"
#: the same files asked for from one on (``?from=N``), each after its length (4 bytes, little-endian): what the
#: live page's script reads
FRAMES_PATH = "/live.frames"
#: the live page's script: when the viewer's page has started the viewer (``window._handle``, set once by Rerun's
#: ``index.html``), it opens a JavaScript channel and hands it the files of :data:`FRAMES_PATH`, asking for the
#: next ones at its next animation frame (each ask makes the view hand over what it logged since:
#: :attr:`RrdStream.on_ask`): a browser is given as many hand-overs as it draws frames, and no more
LIVE_SCRIPT = """<script>
(() => {
  let handle = null;
  // what the tab handed to the viewer; next: the number of the file to ask from (the gate says it: a tab that
  // opens late is handed the static part and the recent window, not the session from its start)
  const took = window.isacView = {files: 0, bytes: 0, asks: 0, next: 0};
  Object.defineProperty(window, "_handle", {configurable: true, get: () => handle,
    set: (h) => { handle = h; feed(h); }});
  const nextFrame = () => new Promise((r) => requestAnimationFrame(r));
  async function feed(h) {
    h.open_channel("isac-live", "isac view (live)");
    for (;;) {
      // ask for the files after those taken: the answer waits until there is one; the next ask waits for the
      // tab's next frame, so that a browser that draws slowly asks (and gets chunks) less often
      const r = await fetch("%s?from=" + took.next, {cache: "no-store"});
      if (r.status === 204) break;  // the stream has ended
      if (!r.ok) { await new Promise((w) => setTimeout(w, 1000)); continue; }
      const buf = new Uint8Array(await r.arrayBuffer());
      took.asks += 1;
      took.next = parseInt(r.headers.get("X-Isac-Next") || "0", 10) || took.next;
      for (let at = 0; buf.length - at >= 4;) {
        const n = new DataView(buf.buffer, buf.byteOffset + at, 4).getUint32(0, true);
        h.send_rrd_to_channel("isac-live", buf.subarray(at + 4, at + 4 + n));
        at += 4 + n;
        took.files += 1; took.bytes += n;
      }
      await nextFrame();
    }
  }
})();
</script>""" % FRAMES_PATH

#: the cookie the gate gives the browser that came with the token
COOKIE = "isac_view"
#: what a request without the token or the cookie gets (and nothing else)
REFUSED = "refused: this view needs the token that `isac view` printed (open the URL it gave)\n"
#: request headers not passed on to the viewer's servers (hop-by-hop, and what is the gate's business only)
_DROP_UP = {"host", "cookie", "origin", "referer", "connection", "keep-alive", "te", "trailer",
            "transfer-encoding", "upgrade", "proxy-authorization", "content-length"}
#: response headers not passed back (hop-by-hop; aiohttp frames the body itself)
_DROP_DOWN = {"connection", "keep-alive", "transfer-encoding", "content-length", "trailer", "upgrade"}


class RrdStream:
    """The recording's bytes (an RRD stream, as Rerun's SDK encodes it: a run of whole RRD files, one a hand-over),
    for every browser, bounded the way a live viewer wants them: what is static plus a rolling window.

    Each file is appended with its kind: ``"head"`` (what stays true for the whole session: the recording's
    store info, the blueprint, the body's geometry, anything logged static: kept for the stream's life),
    ``"key"`` (a snapshot of the view's current state, re-logged at the data time ``t``: the agents, the marks on
    the surface, the plan, the arm's pose) or ``"delta"`` (what was logged since). With ``window_s`` (a live
    view) the stream keeps the head files and the files from the newest key at or before ``t - window_s`` on:
    its memory is bounded by the static part and ``window_s`` plus a key's interval of data, however long the
    group runs. A browser that comes (one that asks from file 0) is handed the static part, and the files from
    the newest key at or before ``t - backlog_s`` on (``backlog_s`` None: all that is kept): the state as of that
    key and the data since, then what comes. Without ``window_s`` (a replay, a file that is whole) every file is
    kept.

    Files are numbered from 0 in the order appended (:attr:`next_seq`); a browser asks for those from a number on
    (those dropped are skipped). :meth:`append` is called from the thread that logs; each browser's response
    waits on an asyncio event that an append sets (no polling); :meth:`finish` ends every response once all is
    sent."""

    def __init__(self, window_s: float | None = None, backlog_s: float | None = None) -> None:
        #: the files kept: (number, kind, data time, bytes), in order
        self.files: list[tuple[int, str, float, bytes]] = []
        self.window_s, self.backlog_s = window_s, backlog_s
        self.next_seq = 0
        self.size = 0  # bytes kept
        self.appended = 0  # bytes ever appended
        self.finished = False
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._waiters: set[asyncio.Event] = set()
        #: called (from the gate's thread) when a browser asks for files that are not there yet: the view then
        #: hands over what it logged since, at once
        self.on_ask: Any = None
        #: a browser waits for files (read by the view's pump)
        self.asked = False

    def append(self, data: bytes | None, *, kind: str = "delta", t: float = 0.0) -> None:
        """Keep one RRD file (``kind``: ``"head"``, ``"key"`` or ``"delta"``; ``t``: the data time it was
        handed over at, seconds), and drop what fell out of the window."""
        if kind not in ("head", "key", "delta"):
            raise ValueError(f"an RRD file's kind is head, key or delta, not {kind!r}")
        if not data:
            return
        with self._lock:
            self.files.append((self.next_seq, kind, float(t), bytes(data)))
            self.next_seq += 1
            self.size += len(data)
            self.appended += len(data)
            self._trim(float(t))
        self._wake()

    def _trim(self, now: float) -> None:
        """Drop the files (not the head's) before the newest key at or before ``now - window_s``."""
        if self.window_s is None:
            return
        cut = None
        for i, (_n, kind, t, _d) in enumerate(self.files):
            if kind == "key" and t <= now - self.window_s:
                cut = i
        if not cut:
            return
        kept = [f for f in self.files[:cut] if f[1] == "head"] + self.files[cut:]
        self.size = sum(len(f[3]) for f in kept)
        self.files = kept

    def since(self, seq: int) -> tuple[list[bytes], int]:
        """The kept files numbered ``seq`` or more, in order (for ``seq`` 0: what a new browser is handed: the
        head files and those from the newest key at or before ``backlog_s`` ago), and the number to ask from
        next."""
        with self._lock:
            if seq == 0 and self.backlog_s is not None and self.files:
                now = self.files[-1][2]
                keys = [n for n, kind, t, _d in self.files if kind == "key" and t <= now - self.backlog_s]
                if keys:
                    return [d for n, kind, _t, d in self.files if kind == "head" or n >= keys[-1]], self.next_seq
            return [d for n, _k, _t, d in self.files if n >= seq], self.next_seq

    def finish(self) -> None:
        self.finished = True
        self._wake()

    def _wake(self) -> None:
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self._set_all)

    def _set_all(self) -> None:
        for ev in self._waiters:
            ev.set()

    async def answer(self, request: Any) -> Any:
        """The kept files numbered from ``?from=N`` on, each after its length (4 bytes, little-endian), once there
        is one, with the number to ask from next (header ``X-Isac-Next``); 204 when the stream has ended and all
        was sent; 400 for a ``from`` that is not a count."""
        from aiohttp import web

        try:
            start = int(request.query.get("from", "0"))
        except ValueError:
            return web.Response(status=400, text="from= wants the number of files taken\n")
        if start < 0:
            return web.Response(status=400, text="from= wants the number of files taken\n")
        ev = asyncio.Event()
        self._waiters.add(ev)
        try:
            while start >= self.next_seq and not self.finished:
                ev.clear()
                self.asked = True
                if self.on_ask is not None:
                    self.on_ask()
                await ev.wait()
        finally:
            self._waiters.discard(ev)
        files, nxt = self.since(start)
        if not files:
            return web.Response(status=204)
        body = b"".join(len(f).to_bytes(4, "little") + f for f in files)
        return web.Response(body=body, headers={"Content-Type": "application/octet-stream",
                                                "Cache-Control": "no-store", "X-Isac-Next": str(nxt)})

    async def serve(self, request: Any, *, framed: bool = False) -> Any:
        """Send the kept files (the static part and the window), then each as it comes (``framed``: each after
        its length, 4 bytes little-endian), until :meth:`finish` or the browser goes."""
        from aiohttp import web

        resp = web.StreamResponse(headers={"Content-Type": "application/octet-stream", "Cache-Control": "no-store"})
        await resp.prepare(request)
        ev = asyncio.Event()
        self._waiters.add(ev)
        sent = 0  # the number of the next file to send
        try:
            while True:
                ev.clear()
                files, nxt = self.since(sent)
                for data in files:
                    await resp.write(len(data).to_bytes(4, "little") + data if framed else data)
                sent = nxt
                if self.finished and sent >= self.next_seq:
                    break
                if sent >= self.next_seq:
                    await ev.wait()
            await resp.write_eof()
        except (ConnectionResetError, asyncio.CancelledError):
            pass  # the browser went away
        finally:
            self._waiters.discard(ev)
        return resp


class Gate:
    """Serve ``stream`` (:class:`RrdStream`) and ``viewer`` (http://127.0.0.1:port of Rerun's web viewer, whose
    files are passed through) on ``bind:port``, to the holder of ``token`` only; runs on a thread of its own
    (:meth:`start`, :meth:`close`). ``live``: the viewer follows the stream (:data:`LIVE_SCRIPT`); else the viewer
    plays it from the start, with its time slider."""

    def __init__(self, *, token: str, viewer: str, stream: RrdStream, bind: str = "127.0.0.1", port: int = 0,
                 live: bool = True):
        self.token, self.viewer, self.stream = token, viewer.rstrip("/"), stream
        self.live = live
        self.bind, self.port = bind, port
        self.refused = 0  # requests refused (a figure for the tests)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: Any = None
        self._client: Any = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="view-gate", daemon=True)

    # -- lifecycle ---------------------------------------------------------------------------------------
    def start(self) -> "Gate":
        self._thread.start()
        self._ready.wait()
        if self._error is not None:
            raise self._error
        return self

    def close(self) -> None:
        loop = self._loop
        if loop is None or not self._thread.is_alive():
            return
        asyncio.run_coroutine_threadsafe(self._shutdown(), loop).result(timeout=10)
        loop.call_soon_threadsafe(loop.stop)
        self._thread.join(timeout=10)

    @property
    def url(self) -> str:
        """The address to open: with the token, which the gate turns into its cookie."""
        host = "127.0.0.1" if self.bind in ("0.0.0.0", "") else ("[::1]" if self.bind == "::" else self.bind)
        return f"http://{host}:{self.port}/?token={quote(self.token)}"

    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        self.stream._loop = loop
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(self._serve())
        except BaseException as exc:  # a port in use, say: said by start()
            self._error = exc
            if self._client is not None:
                loop.run_until_complete(self._client.close())
            loop.close()
            self._ready.set()
            return
        self._ready.set()
        loop.run_forever()
        loop.close()

    async def _serve(self) -> None:
        import aiohttp
        from aiohttp import web

        self._client = aiohttp.ClientSession(auto_decompress=False, timeout=aiohttp.ClientTimeout(total=None),
                                             cookie_jar=aiohttp.DummyCookieJar())
        app = web.Application(client_max_size=64 << 20)
        app.router.add_route("*", "/{tail:.*}", self._handle)
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.bind, self.port)
        await site.start()
        self.port = site._server.sockets[0].getsockname()[1]  # type: ignore[union-attr]

    async def _shutdown(self) -> None:
        if self._client is not None:
            await self._client.close()
        if self._runner is not None:
            await self._runner.cleanup()

    # -- requests ----------------------------------------------------------------------------------------
    def _admitted(self, request: Any) -> bool:
        given = request.query.get("token") or request.cookies.get(COOKIE) or ""
        return hmac.compare_digest(given.encode(), self.token.encode())

    async def _handle(self, request: Any) -> Any:
        from aiohttp import web

        if not self._admitted(request):
            self.refused += 1
            return web.Response(status=403, text=REFUSED)
        if "token" in request.query and request.method == "GET" and request.path == "/":
            # the token becomes the cookie, and the viewer's page is opened on the gate's own stream: a live one
            # by the page's script, a replay by URL
            target = ("/?hide_welcome_screen" if self.live
                      else "/?url=" + quote(f"http://{request.host}{STREAM_PATH}", safe=""))
            resp = web.HTTPFound(target)
            resp.set_cookie(COOKIE, self.token, httponly=True, samesite="Strict", path="/")
            return resp
        if request.path == STREAM_PATH:
            return await self.stream.serve(request)
        if request.path == FRAMES_PATH:
            return await self.stream.answer(request)
        return await self._forward(request, self.viewer)

    async def _forward(self, request: Any, upstream: str) -> Any:
        import aiohttp
        from aiohttp import web

        headers = {k: v for k, v in request.headers.items() if k.lower() not in _DROP_UP}
        body = await request.read() if request.can_read_body else None
        try:
            up = await self._client.request(request.method, upstream + request.rel_url.path_qs, headers=headers,
                                            data=body, allow_redirects=False)
        except aiohttp.ClientError as exc:
            return web.Response(status=502, text=f"the viewer behind the gate did not answer: {exc}\n")
        try:
            resp = web.StreamResponse(status=up.status, reason=up.reason)
            for k, v in up.headers.items():
                if k.lower() not in _DROP_DOWN:
                    resp.headers.add(k, v)
            # the page may fetch from the gate only: no data leaves for another host, no usage report either
            resp.headers["Content-Security-Policy"] = "connect-src 'self'"
            if self.live and request.path in ("/", "/index.html") and up.status == 200 \
                    and "text/html" in up.headers.get("Content-Type", "") and "content-encoding" not in up.headers:
                await self._html_with_script(request, resp, await up.read())
                return resp
            await resp.prepare(request)
            async for chunk in up.content.iter_any():
                await resp.write(chunk)
            await resp.write_eof()
        except (ConnectionResetError, aiohttp.ClientError):
            pass  # the browser went away (a page closed or reloaded) or the viewer's server did: nothing to say
        finally:
            up.release()
        return resp

    @staticmethod
    async def _html_with_script(request: Any, resp: Any, body: bytes) -> None:
        """The viewer's ``index.html`` with :data:`LIVE_SCRIPT` at its end (it runs as the document is read,
        before the viewer has started and set its handle)."""
        html = body.decode("utf-8")
        at = html.rfind("</body>")
        html = html[:at] + LIVE_SCRIPT + html[at:] if at >= 0 else html + LIVE_SCRIPT
        await resp.prepare(request)
        await resp.write(html.encode("utf-8"))
        await resp.write_eof()
