"""Blackboard traffic to and from MCAP files (``isac record``, ``isac replay``), as ``ros2 bag`` does.

One MCAP channel per key (the topic is the full key, ``isac/<robot>/sensor/joint_state``), each with the JSON
schema of the envelope its kind travels in (encoding ``jsonschema``) and its messages as JSON (encoding
``json``), so a file opens in Foxglove and in the ROS 2 tools that read MCAP. The sensor samples, binary frames
on the wire, are written as their JSON; replay encodes them back.

Recording never blocks Zenoh: the subscriber's callback hands the raw bytes and their arrival time to a
queue, and a write thread decodes and writes them. Each message's ``sequence`` is the sender's ``seq``. A
sender numbers its requests and replies with the same counter, so a gap in its numbers is no loss; the
sensor streams (``sensor/*``) carry one sample per control step of the simulation clock, and a step of their
``t_sim`` larger than the key's own is a sample the recorder did not get (:attr:`Recorder.lost`).

The sensor streams are on demand (the actuator sends them decimated while nobody consumes them): a recorder
whose keys take one demands it at full rate for as long as it records (``Blackboard.want``). The samples that
come before the actuator has heard of the demand are recorded as they came (at the rest rate), and their
steps are not counted as losses: the count starts at the stream's first step at its own rate.

Replay is guarded (secure by default): it needs the group's credential (it publishes on keys only the group's
own user may), never sends ``cmd/**`` (setpoints and controls move the arm) unless asked, and never repeats
what a live agent of the target group says itself: a message whose source is alive there is skipped, so
replaying a teaching session into a group without an actuator plays the arm's part and nothing else.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from . import keys as K
from .blackboard import Blackboard, _source_of
from .messages import _TYPED, MessageError, decode, encode

__all__ = ["Recorder", "ReplayStats", "replay", "schema_for", "read_summary", "ReplayError"]

#: MCAP profile and metadata name
PROFILE = ""
METADATA = "isac"


class ReplayError(ValueError):
    pass


def schema_for(key: str) -> tuple[str, bytes]:
    """The MCAP schema (name, JSON schema bytes) of the messages on ``key``: its kinds' typed envelopes."""
    spec = K.match(key)
    kinds = [k for k in (spec.kinds if spec else ()) if k in _TYPED]
    if len(kinds) == 1:
        return f"isac.{kinds[0]}", json.dumps(_TYPED[kinds[0]].model_json_schema()).encode()
    if kinds:
        return ("isac." + "|".join(kinds),
                json.dumps({"oneOf": [_TYPED[k].model_json_schema() for k in kinds]}).encode())
    return "isac.envelope", json.dumps({"type": "object", "description": "an isac-arch envelope"}).encode()


@dataclass
class _Stats:
    messages: int = 0
    bytes_in: int = 0
    invalid: int = 0
    by_key: dict[str, int] = field(default_factory=dict)
    #: per sensor key: its last t_sim and every step of t_sim between two samples
    steps: dict[str, list[Any]] = field(default_factory=dict)
    write_thread_cpu_s: float = 0.0
    max_backlog: int = 0


class Recorder:
    """Record the blackboard's traffic on ``keyexprs`` into an MCAP file.

    Parameters
    ----------
    bb : Blackboard
        A connection to the group (the CLI's login may subscribe to every key of the robot).
    path : Path
        The ``.mcap`` file to write (replaced if it exists).
    keyexprs : list of str
        Absolute key expressions, e.g. ``["isac/isac/**"]``.
    """

    def __init__(self, bb: Blackboard, path: Path, keyexprs: list[str]):
        from mcap.writer import CompressionType, Writer  # the mcap library's names

        self.bb = bb
        self.path = Path(path)
        self.keyexprs = list(keyexprs)
        self._fh = open(self.path, "wb")
        # zstd chunks: a 500 Hz sensor stream compresses about 5x; the write thread pays for it, not Zenoh's
        self._w = Writer(self._fh, compression=CompressionType.ZSTD)
        self._w.start(profile=PROFILE, library="isac-arch")
        self._q: "queue.SimpleQueue[tuple[str, bytes, int] | None]" = queue.SimpleQueue()
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._subs: list[Any] = []
        self._wants: list[Any] = []
        self.stats = _Stats()
        self.started_ns = time.time_ns()
        self._thread = threading.Thread(target=self._write_loop, name="mcap-record", daemon=True)

    def start(self) -> "Recorder":
        self._thread.start()
        q = self._q

        def on_sample(sample: Any) -> None:
            # Zenoh's thread: the bytes and their arrival time go to the write thread, nothing else happens here
            q.put((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

        for k in self.keyexprs:
            self._subs.append(self.bb.session.declare_subscriber(k, on_sample))
        # the on-demand streams these keys take: at full rate while recording
        streams = sorted({n for k in self.keyexprs for n in K.on_demand_streams(self.bb.robot, k)})
        self._wants = [self.bb.want(n) for n in streams]
        return self

    def _channel(self, key: str) -> int:
        cid = self._channels.get(key)
        if cid is None:
            name, data = schema_for(key)
            sid = self._schemas.get(name)
            if sid is None:
                sid = self._schemas[name] = self._w.register_schema(name=name, encoding="jsonschema", data=data)
            cid = self._channels[key] = self._w.register_channel(topic=key, message_encoding="json", schema_id=sid)
        return cid

    def _write_loop(self) -> None:
        st = self.stats
        t_cpu = time.thread_time()
        while True:
            item = self._q.get()
            if item is None:
                break
            key, raw, t_ns = item
            st.bytes_in += len(raw)
            try:
                env, _ = decode(raw)
            except MessageError:
                st.invalid += 1  # not a message of the blackboard: nothing to replay, counted
                continue
            # JSON on the wire is written as it came; a binary sensor frame as its JSON
            data = raw if raw[:1] == b"{" else env.model_dump_json().encode()
            self._w.add_message(channel_id=self._channel(key), log_time=t_ns, data=data,
                                publish_time=int(env.t * 1e9), sequence=env.seq & 0xFFFFFFFF)
            st.messages += 1
            st.by_key[key] = st.by_key.get(key, 0) + 1
            # sensor/* only: the actuator publishes them every control step; percepts come when the encoder
            # decides (a force percept also on a change of contact), so their steps say nothing of losses
            t_sim = getattr(env.payload, "t_sim", None) if "/sensor/" in key else None
            if t_sim is not None:
                s = st.steps.get(key)
                if s is None:
                    st.steps[key] = [t_sim, []]
                else:
                    if t_sim > s[0]:  # a step back is a restarted clock, not a loss
                        s[1].append(t_sim - s[0])
                    s[0] = t_sim
            if st.messages % 256 == 0:
                st.max_backlog = max(st.max_backlog, self._q.qsize())
        st.write_thread_cpu_s = time.thread_time() - t_cpu

    def lost_by_key(self) -> dict[str, int]:
        """Samples of each sensor stream missing between its first and last recorded ones: a step of t_sim of
        k times the stream's own step (its median) is k - 1 samples lost. The median, not the smallest: with
        the 1 ms physics step one short step of t_sim (a sample published between control steps) made every
        ordinary 2 ms step count as a loss."""
        out = {}
        for key, (_, steps) in self.stats.steps.items():
            if steps:
                dt = float(np.median(steps))
                # the stream at its rest rate before the publisher heard the demand: no loss
                first = next((i for i, x in enumerate(steps) if x < 1.5 * dt), len(steps))
                out[key] = int(sum(max(0, round(x / dt) - 1) for x in steps[first:]))
        return out

    @property
    def lost(self) -> int:
        return sum(self.lost_by_key().values())

    def stop(self, *, robot: str) -> dict[str, Any]:
        """Stop listening, write what is queued, finish the file; what was recorded."""
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # the session is already closing
                pass
        self._subs.clear()
        for w in self._wants:
            w.release()
        self._wants.clear()
        self._q.put(None)
        self._thread.join()
        ended = time.time_ns()
        st = self.stats
        self._w.add_metadata(METADATA, {
            "robot": robot, "keys": json.dumps(self.keyexprs), "started_ns": str(self.started_ns),
            "ended_ns": str(ended), "messages": str(st.messages), "lost": str(self.lost)})
        self._w.finish()
        self._fh.close()
        return {"file": str(self.path), "messages": st.messages, "keys": dict(sorted(st.by_key.items())),
                "seconds": round((ended - self.started_ns) / 1e9, 3), "bytes_received": st.bytes_in,
                "file_bytes": self.path.stat().st_size, "invalid": st.invalid, "lost": self.lost,
                "lost_by_key": self.lost_by_key(), "write_thread_cpu_s": round(st.write_thread_cpu_s, 3),
                "max_backlog": st.max_backlog}


def read_summary(path: Path) -> dict[str, Any]:
    """Channels (key, schema, message count) and the time span of an MCAP file."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        r = make_reader(fh)
        s = r.get_summary()
        meta = {m.name: dict(m.metadata) for m in r.iter_metadata()}
    if s is None or s.statistics is None:
        raise ReplayError(f"{path}: no summary (the recording was not finished)")
    counts = s.statistics.channel_message_counts
    chans = [{"key": c.topic, "schema": s.schemas[c.schema_id].name if c.schema_id in s.schemas else "",
              "messages": counts.get(cid, 0)} for cid, c in sorted(s.channels.items())]
    return {"channels": chans, "messages": s.statistics.message_count,
            "seconds": (s.statistics.message_end_time - s.statistics.message_start_time) / 1e9,
            "metadata": meta.get(METADATA, {})}


@dataclass
class ReplayStats:
    published: int = 0
    skipped_live: dict[str, int] = field(default_factory=dict)
    skipped_commands: int = 0
    loops: int = 0


def _rebase(key: str, robot: str) -> str:
    parts = key.split("/", 2)
    if len(parts) < 3 or parts[0] != K.ROOT:
        raise ReplayError(f"channel {key!r} is not a key of the blackboard (isac/<robot>/...)")
    return f"{K.ROOT}/{robot}/{parts[2]}"


def replay(bb: Blackboard, path: Path, *, robot: str, live_sources: Iterable[str] = (), rate: float = 1.0,
           loop: bool = False, commands: bool = False, keys: Callable[[str], bool] | None = None,
           stop: Callable[[], bool] | None = None) -> ReplayStats:
    """Publish the messages of ``path`` on ``robot``'s blackboard, spaced as they were recorded (``rate``
    times faster), skipping what a live source says itself and, unless ``commands``, every ``cmd/**``."""
    from mcap.reader import make_reader

    if not rate > 0:
        raise ReplayError(f"--rate must be > 0, got {rate}")
    live = set(live_sources)
    st = ReplayStats()
    while True:
        with open(path, "rb") as fh:
            t0_file = t0_wall = None
            for _schema, channel, msg in make_reader(fh).iter_messages(log_time_order=True):
                if stop is not None and stop():
                    return st
                key = _rebase(channel.topic, robot)
                rel = key.split("/", 2)[2]
                if keys is not None and not keys(key):
                    continue
                if rel.startswith("cmd/") and not commands:
                    st.skipped_commands += 1
                    continue
                src = _source_of(msg.data).decode("utf-8", "replace")
                if src in live:
                    st.skipped_live[src] = st.skipped_live.get(src, 0) + 1
                    continue
                if t0_file is None:
                    t0_file, t0_wall = msg.log_time, time.monotonic()
                due = t0_wall + (msg.log_time - t0_file) / 1e9 / rate
                ahead = due - time.monotonic()
                if ahead > 0.001:
                    time.sleep(ahead)
                try:
                    env, _ = decode(msg.data)
                except MessageError as exc:
                    raise ReplayError(f"{path}: a message on {channel.topic} is not valid: {exc.reason}") from None
                if env.robot != robot:
                    env = env.model_copy(update={"robot": robot})
                bb.put_raw(key, encode(env))
                st.published += 1
        st.loops += 1
        if not loop:
            return st
