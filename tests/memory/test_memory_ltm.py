"""Long-term memory store: lossless arrays, relabel, cascade, concurrency across processes, crash safety."""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import signal
import sqlite3
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

# The spawned children import their bodies from this directory (whatever pytest's import mode).
sys.path.insert(0, str(Path(__file__).parent))
from _ltm_workers import demo_arrays, read_while_writing, write_burst, write_some
from isac_arch.memory import LtmStore, arrays_from_dict
from isac_arch.memory.bench import bench_ltm_store

SPAWN = mp.get_context("spawn")


def _nan_with_payload() -> np.ndarray:
    bits = np.array([0x7FF8_0000_DEAD_BEEF, 0xFFF0_0000_0000_0001], dtype=np.uint64)  # quiet + signalling NaN
    return bits.view(np.float64)


ARRAYS = {
    "f64_nan_inf": np.array([[1.5, np.nan, np.inf], [-np.inf, -0.0, 5e-324]]),
    "f64_nan_payload": _nan_with_payload(),
    "f32": np.arange(12, dtype=np.float32).reshape(3, 4) / 7,
    "f16": np.array([np.nan, 1.0, 65504.0], dtype=np.float16),
    "big_endian": np.arange(5, dtype=">f8") * np.pi,
    "i8": np.array([-128, 0, 127], dtype=np.int8),
    "i64": np.array([np.iinfo(np.int64).min, np.iinfo(np.int64).max]),
    "u16": np.arange(6, dtype=np.uint16).reshape(2, 3),
    "bool": np.array([[True, False], [False, True]]),
    "c128": np.array([1 + 2j, np.nan + 1j]),
    "zero_d": np.array(3.25),
    "zero_d_int": np.array(7, dtype=np.int32),
    "empty": np.empty((0, 7)),
    "empty_1d_int": np.array([], dtype=np.int64),
    "fortran": np.asfortranarray(np.arange(6.0).reshape(2, 3)),
    "strided": np.arange(20.0)[::3],
    "unicode": np.array(["three", "7"]),
    "bytes": np.array([b"ab", b"c"]),
    "datetime": np.array(["2024-01-01T00:00:00"], dtype="datetime64[s]"),
    "theta_300x7": np.random.default_rng(0).standard_normal((300, 7)),
}


def _bit_identical(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.fixture
def path(tmp_path: Path) -> str:
    return str(tmp_path / "ltm.sqlite")


def test_array_round_trip_is_bit_identical(path: str) -> None:
    with LtmStore(path) as store:
        entry_id = store.put("procedural", "behaviour_model", meta={"n": 1}, arrays=ARRAYS, skill="writing", label="3")
    with LtmStore(path) as store:  # reopened: what is on disk, not a cache
        entry = store.get(entry_id)
    assert set(entry.arrays) == set(ARRAYS) and entry.array_names == tuple(sorted(ARRAYS))
    for name, arr in ARRAYS.items():
        got = entry.arrays[name]
        assert _bit_identical(got, np.asarray(arr)), name
        assert got.flags.writeable
    # Lossless through the JSON form too (what an agent sends over the blackboard).
    d = json.loads(json.dumps(entry.to_dict(array_data=True)))
    assert d["arrays"]["zero_d"] == {"dtype": "<f8", "shape": [], "npy_b64": d["arrays"]["zero_d"]["npy_b64"]}
    back = arrays_from_dict(d)
    assert all(_bit_identical(back[n], np.asarray(a)) for n, a in ARRAYS.items())


def test_get_can_leave_out_arrays_by_prefix(path: str) -> None:
    # the executive plans from a model's numbers and leaves its pictures ("png_...") in the store; "_" is not a
    # wildcard here
    arrays = {"png_knowledge": np.zeros(3, np.uint8), "pngXa": np.ones(2), "w": np.arange(4.0)}
    with LtmStore(path) as store:
        entry_id = store.put("procedural", "behaviour_model", arrays=arrays, skill="writing", label="3")
        assert set(store.get(entry_id, skip_prefix="png_").arrays) == {"pngXa", "w"}
        assert set(store.get(entry_id, skip_prefix="").arrays) == set(arrays)
        assert set(store.get(entry_id).arrays) == set(arrays)


def test_object_dtype_refused_and_nothing_stored(path: str) -> None:
    with LtmStore(path) as store:
        with pytest.raises(TypeError, match="array 'ragged' has dtype object"):
            store.put("episodic", "demonstration", meta={}, arrays={"ok": np.ones(3), "ragged": np.array([1, "a", None], dtype=object)})
        with pytest.raises(ValueError, match="meta contains NaN"):
            store.put("episodic", "demonstration", meta={"err": float("nan")})
        with pytest.raises(TypeError, match="meta must be JSON-serialisable"):
            store.put("episodic", "demonstration", meta={"f": object()})
        with pytest.raises(ValueError, match="memory must be one of"):
            store.put("lexical", "x", meta={})
        assert store.count() == 0
        assert store.put("episodic", "demonstration", meta={}) == "ep-000001"  # no id was consumed


def test_ids_status_filters_and_listing(path: str) -> None:
    t = iter(range(100, 200))
    with LtmStore(path, clock=lambda: float(next(t))) as store:
        demo = store.put("episodic", "demonstration", meta={"writer": "w1"}, arrays={"theta": np.zeros((4, 7))}, skill="writing")
        model = store.put("procedural", "behaviour_model", meta={}, label="3", skill="writing", parent=demo)
        lex = store.put("semantic", "label", meta={"text": "three"}, label="3")
        demo2 = store.put("episodic", "demonstration", meta={})
        run = store.put("episodic", "execution", meta={"read_back": "3"}, label="3", status="success", parent=model)
        assert (demo, model, lex, demo2, run) == ("ep-000001", "proc-000001", "sem-000001", "ep-000002", "ep-000003")
        # A demonstration no skill could label is stored, unlabelled.
        e = store.get(demo2)
        assert (e.label, e.status, e.skill, e.parent, e.memory) == (None, "unlabelled", None, None, "episodic")
        assert store.get(model).status == "labelled" and store.get(model).parent == demo
        assert [x.id for x in store.list(memory="episodic")] == [demo, demo2, run]
        assert [x.id for x in store.list(memory="episodic", newest_first=True, limit=2)] == [run, demo2]
        assert [x.id for x in store.list(label="3")] == [model, lex, run]
        assert [x.id for x in store.list(status="unlabelled")] == [demo, demo2]
        assert [x.id for x in store.list(skill="writing", kind="behaviour_model")] == [model]
        assert [x.id for x in store.list(parent=model)] == [run]
        listed = store.list(memory="episodic", limit=1)[0]
        assert listed.arrays == {} and listed.array_names == ("theta",)
        assert store.count() == 5 and store.count(memory="episodic") == 3 and store.count(label="3") == 3
        assert demo in store and "ep-999999" not in store
        assert json.loads(json.dumps([x.to_dict() for x in store.list()]))[0]["meta"] == {"writer": "w1"}
        assert store.get(demo).created == 100.0
        with pytest.raises(KeyError, match="parent 'ep-000404' does not exist"):
            store.put("procedural", "behaviour_model", meta={}, parent="ep-000404")


def test_relabel_keeps_history(path: str) -> None:
    t = iter([1.0, 2.0, 3.0])
    with LtmStore(path, clock=lambda: next(t)) as store:
        demo = store.put("episodic", "demonstration", meta={"writer": "w"}, arrays={"theta": np.ones((3, 7))})
        e = store.relabel(demo, "7")
        assert (e.label, e.status, e.updated, e.created) == ("7", "labelled", 2.0, 1.0)
        e = store.relabel(demo, "1")
        assert e.label == "1"
        assert e.meta == {
            "writer": "w",
            "label_history": [
                {"label": None, "status": "unlabelled", "changed": 2.0},
                {"label": "7", "status": "labelled", "changed": 3.0},
            ],
        }
        assert _bit_identical(store.get(demo).arrays["theta"], np.ones((3, 7)))  # arrays untouched


def test_update_meta_and_status(path: str) -> None:
    with LtmStore(path) as store:
        run = store.put("episodic", "execution", meta={"a": 1, "b": 2}, status="running")
        assert store.update_meta(run, {"b": 3, "c": np.float32(0.5)}).meta == {"a": 1, "b": 3, "c": 0.5}
        assert store.update_status(run, "failure").status == "failure"


def test_delete_cascades_to_arrays(path: str) -> None:
    with LtmStore(path) as store:
        demo = store.put("episodic", "demonstration", meta={}, arrays={"theta": np.ones((5, 7)), "t": np.arange(5.0)})
        model = store.put("procedural", "behaviour_model", meta={}, arrays={"w": np.ones(25)}, parent=demo)
        store.delete(demo)
        assert demo not in store
        assert store.get(model).parent is None  # provenance link cleared, model kept
        assert store.integrity_check() == "ok"
        with pytest.raises(KeyError, match="no entry 'ep-000001'"):
            store.delete(demo)
        assert store.put("episodic", "demonstration", meta={}) == "ep-000002"  # ids never reused
    raw = sqlite3.connect(path)
    assert raw.execute("SELECT count(*) FROM arrays WHERE entry_id = ?", (demo,)).fetchone()[0] == 0
    assert raw.execute("SELECT count(*) FROM arrays").fetchone()[0] == 1
    raw.close()


def test_unknown_id_errors(path: str) -> None:
    with LtmStore(path) as store:
        for call in (lambda: store.get("ep-000042"), lambda: store.relabel("ep-000042", "3"),
                     lambda: store.update_meta("ep-000042", {}), lambda: store.delete("ep-000042")):
            with pytest.raises(KeyError, match=r"no entry 'ep-000042' in .*ltm\.sqlite; ids look like"):
                call()


def test_pragmas_readonly_and_close(path: str) -> None:
    with pytest.raises(FileNotFoundError, match="does not exist"):
        LtmStore(path, readonly=True)
    store = LtmStore(path)
    assert store._conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert store._conn.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    assert store._conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1
    assert store._conn.execute("PRAGMA busy_timeout").fetchone()[0] == 10_000
    with LtmStore(path, synchronous="NORMAL") as normal:
        assert normal._conn.execute("PRAGMA synchronous").fetchone()[0] == 1
    entry_id = store.put("semantic", "label", meta={}, label="3")
    with LtmStore(path, readonly=True) as ro:
        assert ro.get(entry_id).label == "3"
        with pytest.raises(PermissionError, match="readonly=True"):
            ro.put("semantic", "label", meta={})
    store.close()
    store.close()
    with pytest.raises(RuntimeError, match="is closed"):
        store.count()


def test_migration_hook(path: str) -> None:
    LtmStore(path).close()
    raw = sqlite3.connect(path)
    with raw:
        raw.execute("UPDATE meta SET value = '0' WHERE key = 'schema_version'")
    raw.close()
    with pytest.raises(RuntimeError, match="open it once with readonly=False"):
        LtmStore(path, readonly=True)
    with pytest.raises(RuntimeError, match="no migration from schema 0 to 1"):
        LtmStore(path, migrations={})

    def add_table(conn: sqlite3.Connection) -> None:
        conn.execute("CREATE TABLE migrated (x INTEGER)")

    with LtmStore(path, migrations={0: add_table}) as store:
        assert store.schema_version == 1
        assert store._conn.execute("SELECT name FROM sqlite_master WHERE name = 'migrated'").fetchone() == ("migrated",)
    raw = sqlite3.connect(path)
    with raw:
        raw.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    raw.close()
    with pytest.raises(RuntimeError, match="schema version 99, newer than"):
        LtmStore(path)


def test_threads_share_one_store(path: str) -> None:
    with LtmStore(path) as store:
        ids: list[str] = []
        lock = threading.Lock()

        def work() -> None:
            for i in range(25):
                entry_id = store.put("episodic", "demonstration", meta={"i": i}, arrays={"x": np.full(10, i)})
                with lock:
                    ids.append(entry_id)

        threads = [threading.Thread(target=work) for _ in range(4)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        assert sorted(ids) == [f"ep-{k:06d}" for k in range(1, 101)]
        assert store.count() == 100


def test_reader_in_another_process_while_writing(path: str) -> None:
    n = 120
    store = LtmStore(path)
    recv, send = SPAWN.Pipe(duplex=False)
    reader = SPAWN.Process(target=read_while_writing, args=(path, n, 60.0, send))
    reader.start()
    send.close()
    assert recv.poll(30) and recv.recv() == "ready"
    for i in range(n):
        store.put("episodic", "demonstration", meta={"i": i}, arrays=demo_arrays(i, rows=50))
    assert recv.poll(60)
    counts, errors, checked = recv.recv()
    reader.join(10)
    store.close()
    assert errors == []
    assert counts[-1] == n
    assert len(counts) >= 3 and counts == sorted(counts)  # saw intermediate states, monotone
    assert checked >= 3


def test_two_writer_processes(path: str) -> None:
    LtmStore(path).close()
    pipes = [SPAWN.Pipe(duplex=False) for _ in range(2)]
    procs = [SPAWN.Process(target=write_some, args=(path, 40, tag, s)) for tag, (_, s) in zip("ab", pipes)]
    for p in procs:
        p.start()
    ids = [i for r, _ in pipes for i in r.recv()]
    for p in procs:
        p.join(30)
    assert sorted(ids) == [f"sem-{k:06d}" for k in range(1, 81)]  # BEGIN IMMEDIATE: no id handed out twice
    with LtmStore(path, readonly=True) as store:
        assert store.count() == 80 and store.integrity_check() == "ok"


@pytest.mark.parametrize("synchronous", ["FULL", "NORMAL"])
def test_kill_9_mid_burst_loses_no_committed_entry(path: str, synchronous: str) -> None:
    rng = np.random.default_rng(42)
    acked: dict[str, int] = {}
    start = 0
    for _round in range(3):
        recv, send = SPAWN.Pipe(duplex=False)
        child = SPAWN.Process(target=write_burst, args=(path, synchronous, start, 100_000, send))
        child.start()
        send.close()
        assert recv.poll(30) and recv.recv() == ("ready", -1)
        kill_after = int(rng.integers(10, 60))
        while len(acked) < kill_after + start:
            entry_id, i = recv.recv()
            acked[entry_id] = i
        os.kill(child.pid, signal.SIGKILL)  # mid-burst: the child is inside put() or about to be
        child.join(10)
        assert child.exitcode == -signal.SIGKILL
        try:  # acknowledgements already in the pipe were committed too
            while recv.poll(1):
                entry_id, i = recv.recv()
                acked[entry_id] = i
        except EOFError:
            pass
        recv.close()
        with LtmStore(path) as store:
            assert store.integrity_check() == "ok"
            stored = {e.id: e for e in store.list()}
            start = store.count()
            for entry_id, i in acked.items():
                assert entry_id in stored, f"{entry_id} was committed (put returned) but is missing"
                entry = store.get(entry_id)
                assert entry.meta == {"i": i} and entry.skill == "burst"
                want = demo_arrays(i)
                assert set(entry.arrays) == set(want)
                assert all(_bit_identical(entry.arrays[k], want[k]) for k in want)
            # Nothing half-written: every stored entry has all three arrays.
            assert all(e.array_names == ("i", "mask", "theta") for e in stored.values())
        # Entries committed after the last acknowledgement may exist; the next round continues after them.
        acked.update({e.id: e.meta["i"] for e in stored.values()})
    assert len(acked) >= 30


def test_bench_reports_rates() -> None:
    result = bench_ltm_store(n=20, array_shape=(300, 7))
    assert result["n"] == 20 and result["array_bytes"] == 300 * 7 * 8
    assert result["bit_identical"] is True
    # the rates themselves are `isac bench ltm`'s figures; here only that they were measured
    assert all(math.isfinite(result[k]) and result[k] > 0 for k in ("writes_per_s", "reads_per_s"))
    assert json.loads(json.dumps(result)) == result
