"""A view served: Rerun's web viewer on a private loopback port, the gate in front of it with the recording's
stream, and what feeds them (a live group's blackboard, or a recording).

:class:`View` owns every part and closes each explicitly (:meth:`View.close`); :func:`feed_live` and
:func:`feed_recording` are the two sources. A live view is a client of the group with the CLI's credential: it
subscribes to the robot's keys (no stream is demanded at full rate: the view sees what flows anyway, the arm
at its control rate while it moves, at the rest rate while it rests), asks the supervisor for its agents at the
start and again at each change of an agent's liveliness (a callback, never a poll), and logs each message as
it comes, on one thread that waits on its inbox.
"""

from __future__ import annotations

import json
import os
import queue
import secrets
import sys
import threading
import time
from pathlib import Path
from typing import Any

from ._gate import Gate, RrdStream
from ._scene import LIVE_SERIES_WINDOW_S, TRACKING_SERIES, BodyScene, ViewFeed, blueprint

__all__ = ["View", "feed_live", "feed_recording", "ViewError"]

_TRACE = bool(os.environ.get("ISAC_VIEW_TRACE"))
#: the times a second the recording's new bytes are handed over when no browser asks for them (a browser's
#: page asks at each of its frames, and is answered at once: :data:`isac_arch.view._gate.LIVE_SCRIPT`). Each
#: hand-over is one whole RRD file of the SDK's (header, one chunk per entity that changed, footer), and the
#: viewer takes in ~10 ms of messages a frame (Rerun's ``receive_messages``): at the 1 frame a second of a
#: software renderer on a loaded machine, hand-overs faster than its frames were more chunks than it took in
#: (it fell behind the arm by more each second). (0.1 a second between asks, fewer and bigger chunks for a
#: browser that comes later, was no better: 49-52 s behind, against 40 s at 1.)
PUMP_HZ = 1.0
#: the data a live view's gate keeps and hands a browser that comes (besides what is static), seconds of the
#: senders' clock: what its time series show
WINDOW_S = LIVE_SERIES_WINDOW_S
#: how often (seconds of data) the view logs a snapshot of its state again (:meth:`ViewFeed.snapshot`), where a
#: browser that comes late starts: the gate keeps at most ``WINDOW_S + KEY_EVERY_S`` of data
KEY_EVERY_S = 5.0
#: a browser that comes is handed the static part and the data from the newest key at or before this many
#: seconds ago (0: the newest key, at most ``KEY_EVERY_S`` of data): the viewer takes in ~10 ms of messages a
#: frame, and at the ~1 frame a second of a software renderer each second handed first is more behind
BACKLOG_S = 0.0


class ViewError(RuntimeError):
    """The view could not be served (a port in use, Rerun missing): said in one line."""


class View:
    """Rerun's viewer behind the gate, and the feed that logs into its recording.

    Parameters
    ----------
    body : BodySpec
        The body to draw (the group's, ``--body``).
    robot : str
        The robot whose keys are read.
    bind, port : str, int
        Where the gate listens (default loopback, a free port): the only address a browser uses.
    token : str, optional
        The token the gate admits (default: a new random one, printed in :attr:`url`).
    replay : bool
        A recording's view: the time panel (its slider) is open.
    """

    def __init__(self, body: Any, *, robot: str, bind: str = "127.0.0.1", port: int = 0, token: str | None = None,
                 replay: bool = False, name: str = "isac-arch"):
        try:
            import rerun as rr
        except ImportError:
            raise ViewError("the view needs Rerun: pip install 'isac-arch[view]' (rerun-sdk, aiohttp)") from None
        self.replay = replay
        self.token = token or secrets.token_urlsafe(24)
        # chunks are made at each hand-over only (its read flushes the batcher): one chunk per entity and
        # hand-over, however long between two (a tick or a size would cut more, which the viewer pays for)
        self.rec = rr.RecordingStream(name, recording_id=f"isac-view-{robot}-{secrets.token_hex(6)}",
                                      batcher_config=rr.ChunkBatcherConfig(flush_tick=3600.0,
                                                                           flush_num_bytes=256 << 20,
                                                                           flush_num_rows=1 << 20))
        self.rec.set_log_time_enabled(False)  # one timeline, "time": the senders' clock
        self._bytes = self.rec.binary_stream()
        # a live view keeps the static part and a rolling window; a replay's file is whole and kept whole
        self.stream = RrdStream(window_s=None if replay else WINDOW_S, backlog_s=None if replay else BACKLOG_S)
        self._next_pump = 0.0
        self._next_key: float | None = None
        from ..bench.blackboard import free_port

        web_port = free_port()
        try:
            rr.serve_web_viewer(bind_ip="127.0.0.1", web_port=web_port, open_browser=False)
        except RuntimeError as exc:
            raise ViewError(f"Rerun's viewer could not be served on loopback: {exc}") from None
        self.gate = Gate(token=self.token, viewer=f"http://127.0.0.1:{web_port}", stream=self.stream, bind=bind,
                         port=port, live=not replay)
        try:
            self.gate.start()
        except OSError as exc:
            self.rec.disconnect()
            raise ViewError(f"the view cannot listen on {bind}:{port}: {exc.strerror or exc}") from None
        self.scene = BodyScene(body)
        self.feed = ViewFeed(self.rec, self.scene, robot=robot)
        self.feed.around_static = self._log_static
        self.feed.on_new_layer = lambda layers: self._log_static(
            lambda: self.rec.send_blueprint(blueprint(layers, replay=replay), make_active=True))
        self.rec.send_blueprint(blueprint([], replay=replay), make_active=True)
        self.scene.log_static(self.rec)
        self.rec.log("joints", rr.SeriesLines(names=list(body.joints)), static=True)
        self.rec.log("tracking", rr.SeriesLines(names=TRACKING_SERIES), static=True)
        self.pump(force=True, kind="head")  # the store's info, the blueprint, the body: kept for the view's life
        self.feed.log_agents()
        self.pump(force=True)

    @property
    def url(self) -> str:
        return self.gate.url

    def pump(self, *, force: bool = False, kind: str = "delta") -> None:
        """Hand what was logged since to the browsers: when one asked for it, else at most :data:`PUMP_HZ` times a
        second (``force``: now), as one RRD file of ``kind`` (:class:`RrdStream`). A live view logs its state
        again every :data:`KEY_EVERY_S` seconds of data (a ``"key"`` file, where a late browser starts)."""
        now = time.monotonic()
        if force or self.stream.asked or now >= self._next_pump:
            self._next_pump = now + 1.0 / PUMP_HZ
            t = self.feed.last_t if self.feed.last_t is not None else 0.0
            if kind == "delta" and not self.replay and self.feed.last_t is not None \
                    and (self._next_key is None or t >= self._next_key):
                self._next_key = t + KEY_EVERY_S
                self.feed.snapshot()
                kind = "key"
            data = self._bytes.read(flush=True)
            if data:
                self.stream.asked = False
                self.stream.append(data, kind=kind, t=t)

    def _log_static(self, log: Any) -> None:
        """Call ``log``, which logs something static, in a file of its own that the gate keeps (its head): what was
        logged before it is handed over first, as data."""
        self.pump(force=True)
        log()
        self.pump(force=True, kind="head")

    def close(self) -> None:
        if _TRACE and self.feed.marks_logged:
            import numpy as np

            lag = np.array([b - a for a, b in self.feed.marks_logged])
            print(f"view: marks from the actuator's publication to the view's log: p50 {1e3 * np.median(lag):.1f} ms, "
                  f"p95 {1e3 * np.percentile(lag, 95):.1f} ms over {len(lag)} messages", file=sys.stderr, flush=True)
        self.stream.finish()
        self.gate.close()
        self.rec.disconnect()


def feed_live(view: View, bb: Any, stop: threading.Event) -> None:
    """Log the group's traffic until ``stop`` is set (and ``view.wake()`` called, which wakes the waiting thread).

    One thread waits on the inbox (Zenoh's callbacks only queue); the supervisor's list of agents is asked for at
    the start and at each liveliness change, without waiting for it."""
    from .. import keys as K
    from ..blackboard import Incoming, ReplyIn

    robot = bb.robot
    inbox: queue.Queue = queue.Queue()  # unbounded: a full one would block Zenoh's callback
    view.wake = lambda: inbox.put(None)  # type: ignore[attr-defined]
    view.stream.on_ask = view.wake  # a browser asks: the thread hands over what it logged (at its next message)
    bb.subscribe(f"{K.ROOT}/{robot}/**", inbox)
    alive_prefix = K.key(robot, "alive", agent="")

    def on_token(sample: Any) -> None:
        inbox.put(("alive", str(sample.key_expr)[len(alive_prefix):], str(sample.kind) == "SampleKind.PUT"))

    # kept while the view runs (a dropped declaration would end it); closed with the session
    view.alive_sub = bb.session.liveliness().declare_subscriber(K.pattern(robot, "alive"), on_token, history=True)
    _ask_agents(view, bb, inbox)
    while not stop.is_set():
        item = inbox.get()
        if item is None:  # woken: to stop, or a browser asked for what was logged
            view.pump()
            continue
        if isinstance(item, tuple) and item[0] == "alive":
            view.feed.set_alive(item[1], item[2])
            _ask_agents(view, bb, inbox)
        elif isinstance(item, ReplyIn):
            if item.reply is not None and item.reply.ok:
                view.feed.set_agents(list((item.reply.data or {}).get("agents", [])))
        elif isinstance(item, Incoming):
            try:
                view.feed.take(item.key, item.env, item.payload)
            except Exception as exc:  # one message the view cannot draw is said, and the view goes on
                view.rec.log("log/errors", _text_log(f"view: {item.key}: {type(exc).__name__}: {exc}"))
        view.pump()
        if _TRACE:
            view.taken = getattr(view, "taken", 0) + 1
            if view.taken % 100 == 0:
                print(f"view: {view.taken} items, {view.stream.size} bytes, inbox {inbox.qsize()}", file=sys.stderr,
                      flush=True)


def _text_log(text: str) -> Any:
    import rerun as rr

    return rr.TextLog(text[:400], level="WARN")


def _ask_agents(view: View, bb: Any, inbox: queue.Queue) -> None:
    """The supervisor's list of agents, asked without waiting: its answer comes through ``inbox``."""
    try:
        bb.request_async(bb.key("group.query"), "ps", inbox=inbox, timeout=5.0)
    except Exception:
        pass  # no supervisor to ask: the liveliness tokens still say who is alive


def feed_recording(view: View, path: Path) -> dict[str, Any]:
    """Log every message of the MCAP file ``path`` (an ``isac record`` file) on the time it was sent: the
    viewer's time slider then scrubs through it. Returns counts: ``messages``, ``invalid``, ``keys``."""
    from mcap.reader import make_reader

    from ..messages import MessageError, decode

    n = bad = 0
    keys: set[str] = set()
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            try:
                env, payload = decode(message.data)
            except MessageError:
                bad += 1
                continue
            n += 1
            keys.add(channel.topic)
            try:
                view.feed.take(channel.topic, env, payload)
            except Exception as exc:
                bad += 1
                view.rec.log("log/errors", _text_log(f"view: {channel.topic}: {type(exc).__name__}: {exc}"))
            if n % 2000 == 0:
                view.pump(force=True)
    view.pump(force=True)
    view.stream.finish()  # the file is whole: each browser's stream ends once it has all of it
    return {"messages": n, "invalid": bad, "keys": len(keys)}
