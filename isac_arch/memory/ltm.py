"""Long-term memory (LTM): one SQLite file holding the procedural, semantic and episodic memories.

* **procedural**: skills and the behaviour models they learned (e.g. a motion model per label);
* **semantic**: labels and the lexicon (what a label means, its templates);
* **episodic**: every demonstration and every execution, with its outcome. A demonstration no skill could
  label is stored too, with ``label=None`` and status ``"unlabelled"``.

Entries are rows of ``entries``; their numeric data are rows of ``arrays``, each array stored losslessly
as the bytes of an ``.npy`` file (``np.save``/``np.load`` with ``allow_pickle=False``: dtype, byte order,
shape and every bit, NaN payloads included, come back identical; object arrays are refused).

Ids
---
``<prefix>-<counter>`` with the prefix naming the memory (``proc``, ``sem``, ``ep``) and a per-memory
counter zero-padded to six places, e.g. ``ep-000042``. Counters live in the ``meta`` table, advance inside
the inserting transaction (safe with several processes writing) and are never reused after a delete, so
ids are readable, stable, and sort in creation order within a memory (up to 999,999 entries per memory;
past that the id grows longer and only ``created`` orders them).

Durability and concurrency
--------------------------
The file uses WAL journaling, ``foreign_keys=ON`` and a busy timeout, and every write is one
``BEGIN IMMEDIATE`` transaction. With WAL, ``synchronous=NORMAL`` already survives ``kill -9`` of the
process (a committed transaction is in the WAL file in the OS's file cache, which outlives the process); it
can lose the last transactions only on power loss or an OS crash. The default here is ``FULL``, which
fsyncs the WAL at each commit so a committed demonstration also survives power loss: demonstrations come
from a human teaching the arm, are written a few per minute, and the fsync costs milliseconds
(see :func:`isac_arch.memory.bench.bench_ltm_store`). Readers (e.g. a CLI, ``readonly=True``) in other
processes see the last committed state and never block the one that writes.
"""

from __future__ import annotations

import base64
import io
import json
import os
import sqlite3
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Literal, Mapping

import numpy as np

from ._common import check_jsonable, to_jsonable

__all__ = [
    "MEMORIES",
    "ID_PREFIX",
    "SCHEMA_VERSION",
    "MIGRATIONS",
    "FULL_CHECK_MAX_MB",
    "open_check",
    "Entry",
    "LtmCorrupt",
    "LtmStore",
    "array_to_npy",
    "npy_to_array",
    "arrays_from_dict",
]

MEMORIES: tuple[str, ...] = ("procedural", "semantic", "episodic")
ID_PREFIX: dict[str, str] = {"procedural": "proc", "semantic": "sem", "episodic": "ep"}
SCHEMA_VERSION = 1
#: a file up to this size is checked whole when the LTM agent or the CLI opens it (about a second); a larger one
#: every table but the arrays' (``check="tables"``; 10,000 behaviour models, 4.2 GB: 17 s whole, 0.1 s so)
FULL_CHECK_MAX_MB = 256.0

#: Migration hook: ``MIGRATIONS[v](conn)`` upgrades a store from schema ``v`` to ``v + 1``. It runs inside
#: the opening transaction, before ``meta.schema_version`` is bumped. Empty while the schema is at 1.
MIGRATIONS: dict[int, Callable[[sqlite3.Connection], None]] = {}

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS entries (
    id             TEXT PRIMARY KEY,
    memory         TEXT NOT NULL CHECK (memory IN ('procedural', 'semantic', 'episodic')),
    kind           TEXT NOT NULL,
    skill          TEXT,
    label          TEXT,
    status         TEXT NOT NULL,
    created        REAL NOT NULL,
    updated        REAL NOT NULL,
    schema_version INTEGER NOT NULL,
    parent         TEXT REFERENCES entries(id) ON DELETE SET NULL,
    meta           TEXT NOT NULL CHECK (json_valid(meta))
);
CREATE INDEX IF NOT EXISTS entries_memory_kind ON entries(memory, kind);
CREATE INDEX IF NOT EXISTS entries_label ON entries(label);
CREATE INDEX IF NOT EXISTS entries_skill ON entries(skill);
CREATE INDEX IF NOT EXISTS entries_parent ON entries(parent);
CREATE TABLE IF NOT EXISTS arrays (
    entry_id       TEXT NOT NULL REFERENCES entries(id) ON DELETE CASCADE,
    name           TEXT NOT NULL,
    schema_version INTEGER NOT NULL,
    npy            BLOB NOT NULL,
    PRIMARY KEY (entry_id, name)
);
"""

# which request stored which entry: a put that is retried (its answer was lost) returns the entry it stored
# the first time instead of storing a duplicate. Created on every writable open, so a file of any schema has it
# (an older reader ignores it); an entry's delete takes its rows along.
_REQUESTS = """
CREATE TABLE IF NOT EXISTS put_requests (
    request_id TEXT PRIMARY KEY,
    entry_id   TEXT NOT NULL REFERENCES entries(id) ON DELETE CASCADE
)
"""

# the lookups that must not grow with the memory, each an index scanned in order, with no sort: a command's
# model (every filter given, the newest first: the central executive's retrieval, one row read however many models
# there are), a memory's or kind's entries in creation order, and every entry in creation order (``isac memory ls``).
# Created on every writable open (an index is not a schema change: an older file gets them the first time)
_INDEXES = (
    "CREATE INDEX IF NOT EXISTS entries_lookup ON entries(memory, kind, skill, label, status, created, id)",
    "CREATE INDEX IF NOT EXISTS entries_memory_kind_created ON entries(memory, kind, created, id)",
    "CREATE INDEX IF NOT EXISTS entries_created ON entries(created, id)",
)

_COLUMNS = "id, memory, kind, skill, label, status, created, updated, schema_version, parent, meta"
#: filters that are no column of their own: a key of the entry's meta
_COLUMN_OF = {"person": "json_extract(meta, '$.person')"}
_ARRAY_NAMES = "(SELECT group_concat(name, char(31)) FROM arrays a WHERE a.entry_id = entries.id)"
_NO_ENTRY = "LtmStore: no entry {id!r} in {path}; ids look like 'ep-000042'. List them with LtmStore.list()."


def open_check(path: str | os.PathLike[str], max_mb: float = FULL_CHECK_MAX_MB) -> bool | Literal["tables"]:
    """The ``check`` to open ``path`` with: the whole file up to ``max_mb``, else every table but the arrays'."""
    p = os.fspath(path)
    return "tables" if os.path.exists(p) and os.path.getsize(p) > max_mb * 2**20 else True


class LtmCorrupt(RuntimeError):
    """The file failed SQLite's check when it was opened; ``str()`` is one line saying so and what to do."""


def array_to_npy(name: str, value: Any) -> bytes:
    """The ``.npy`` bytes of ``value``; ``TypeError`` for object dtypes (they would need pickle)."""
    arr = np.asarray(value)
    if arr.dtype.hasobject:
        raise TypeError(
            f"LtmStore: array {name!r} has dtype {arr.dtype} (Python objects), which cannot be stored "
            f"without pickle; expected a numeric, bool or fixed-size string dtype. Convert it, e.g. "
            f"np.asarray(x, dtype=float), or put non-numeric data in meta."
        )
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return buf.getvalue()


def npy_to_array(data: bytes) -> np.ndarray:
    """Inverse of :func:`array_to_npy`."""
    return np.load(io.BytesIO(data), allow_pickle=False)


@dataclass
class Entry:
    """One LTM entry: every column of ``entries`` plus its arrays.

    Attributes
    ----------
    id : str
        E.g. ``"ep-000042"``.
    memory : {"procedural", "semantic", "episodic"}
    kind : str
        E.g. ``"demonstration"``, ``"execution"``, ``"behaviour_model"``, ``"label"``.
    skill, label : str or None
    status : str
        E.g. ``"unlabelled"``, ``"labelled"``, or an outcome.
    created, updated : float
        Unix times (the store's clock).
    schema_version : int
        Store schema the row was written with.
    parent : str or None
        Entry this one derives from (e.g. the episode a model was learned from); set to ``None`` if that
        entry is deleted.
    meta : dict
        JSON metadata.
    array_names : tuple of str
        Names of the stored arrays, sorted (always filled).
    arrays : dict of str to ndarray
        The arrays, when loaded (``get(..., arrays=True)``); empty otherwise.
    """

    id: str
    memory: str
    kind: str
    skill: str | None
    label: str | None
    status: str
    created: float
    updated: float
    schema_version: int
    parent: str | None
    meta: dict[str, Any]
    array_names: tuple[str, ...] = ()
    arrays: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    #: the meta as :class:`LtmStore` parsed it from JSON (nothing to convert), None for an entry made otherwise
    _parsed_meta: dict[str, Any] | None = field(default=None, repr=False, compare=False)

    def to_dict(self, *, array_data: bool = False) -> dict[str, Any]:
        """JSON-ready form.

        Parameters
        ----------
        array_data : bool, default False
            If true, each loaded array also carries ``npy_b64``: its ``.npy`` bytes in base64, lossless
            (decode with :func:`arrays_from_dict`). Otherwise only ``dtype`` and ``shape``.
        """
        arrays: dict[str, Any] = {}
        for name, arr in self.arrays.items():
            item: dict[str, Any] = {"dtype": arr.dtype.str, "shape": list(arr.shape)}
            if array_data:
                item["npy_b64"] = base64.b64encode(array_to_npy(name, arr)).decode("ascii")
            arrays[name] = item
        return {
            "id": self.id,
            "memory": self.memory,
            "kind": self.kind,
            "skill": self.skill,
            "label": self.label,
            "status": self.status,
            "created": self.created,
            "updated": self.updated,
            "schema_version": self.schema_version,
            "parent": self.parent,
            # as the store parsed it, the meta is JSON already: converting it again was most of what listing
            # 10,000 models cost the LTM agent (2.2 of 8 s); a meta replaced since is converted (one changed in
            # place is the changer's to keep JSON-able, as it was when stored)
            "meta": self.meta if self.meta is self._parsed_meta else to_jsonable(self.meta),
            "array_names": list(self.array_names),
            "arrays": arrays,
        }


def arrays_from_dict(d: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Decode the arrays of ``Entry.to_dict(array_data=True)`` (or of its ``"arrays"`` value)."""
    items = d.get("arrays", d)
    return {name: npy_to_array(base64.b64decode(item["npy_b64"])) for name, item in items.items()}


class LtmStore:
    """The long-term memory file.

    Parameters
    ----------
    path : str or path-like
        SQLite file; created (with its directory's permission) unless ``readonly``.
    readonly : bool, default False
        Open for reading only (``mode=ro``); writes raise ``PermissionError``. The file must exist.
    synchronous : {"FULL", "NORMAL"}, default "FULL"
        SQLite durability level; see the module docstring.
    timeout_s : float, default 10.0
        How long a statement waits for another process's lock before failing.
    clock : callable, default time.time
        Unix time for ``created``/``updated``.
    migrations : mapping, optional
        Migration steps, default :data:`MIGRATIONS`.
    check : bool or "tables", default True
        ``PRAGMA quick_check`` when opening: of the whole file (True; a damaged file is :class:`LtmCorrupt`
        here), of every table but the arrays' (``"tables"``: a damaged block of an array is found by the read
        that lands on it, as ``sqlite3.DatabaseError``), or none (False).

    Notes
    -----
    Thread-safe: one connection guarded by a lock. Use one store per process; several processes may open
    the same file (writes are serialised by SQLite, waiting up to ``timeout_s``).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        readonly: bool = False,
        synchronous: Literal["FULL", "NORMAL"] = "FULL",
        timeout_s: float = 10.0,
        clock: Callable[[], float] = time.time,
        migrations: Mapping[int, Callable[[sqlite3.Connection], None]] | None = None,
        check: bool | Literal["tables"] = True,
    ) -> None:
        if synchronous not in ("FULL", "NORMAL"):
            raise ValueError(f"LtmStore: synchronous must be 'FULL' or 'NORMAL'; got {synchronous!r}.")
        self.path = os.fspath(path)
        self.readonly = bool(readonly)
        self.clock = clock
        self._lock = threading.RLock()
        if readonly:
            if not os.path.exists(self.path):
                raise FileNotFoundError(
                    f"LtmStore: {self.path} does not exist; a read-only store must open an existing file. "
                    f"Create it first by opening it with readonly=False."
                )
            uri = "file:" + os.path.abspath(self.path) + "?mode=ro"
            self._conn = sqlite3.connect(
                uri, uri=True, timeout=timeout_s, isolation_level=None, check_same_thread=False
            )
        else:
            self._conn = sqlite3.connect(
                self.path, timeout=timeout_s, isolation_level=None, check_same_thread=False
            )
        self._closed = False
        try:
            self._conn.execute(f"PRAGMA busy_timeout = {int(timeout_s * 1000)}")
            self._conn.execute("PRAGMA foreign_keys = ON")
            if check:
                self._quick_check(tables_only=check == "tables")
            if readonly:
                self._conn.execute("PRAGMA query_only = ON")
            else:
                mode = self._conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
                if mode not in ("wal", "memory"):
                    raise RuntimeError(
                        f"LtmStore: could not put {self.path} in WAL mode (got journal_mode={mode!r}); "
                        f"use a local filesystem (WAL does not work over network filesystems)."
                    )
                self._conn.execute(f"PRAGMA synchronous = {synchronous}")
            self._open_schema(MIGRATIONS if migrations is None else migrations)
            if not readonly:
                with self._write() as conn:
                    conn.execute(_REQUESTS)
                    for statement in _INDEXES:
                        conn.execute(statement)
        except sqlite3.DatabaseError as exc:  # not a database, or damaged where the open read it
            self._conn.close()
            raise LtmCorrupt(self._corrupt(str(exc))) from None
        except BaseException:
            self._conn.close()
            raise

    def _corrupt(self, what: str) -> str:
        return (f"LTM file {self.path} is corrupt ({what.splitlines()[0] if what else 'unreadable'}): nothing was "
                f"changed; restore a backup, or move it away to start an empty memory")

    def _quick_check(self, *, tables_only: bool = False) -> None:
        # PRAGMA quick_check reads every database block (not the indexes' contents, as integrity_check does): a damaged
        # file is found when it is opened, not by the first read that lands on the bad block. It reads the whole file:
        # 17 s for the 4.8 GB of 10,000 behaviour models (isac bench scale). ``tables_only`` checks every table but
        # the arrays' (the entries, their indexes, the counters, the requests: what listing and finding read) and
        # leaves the arrays' blocks to be found damaged by the read that lands on one
        if tables_only:
            names = [r[0] for r in self._conn.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table' AND name != 'arrays'").fetchall()]
            rows = [line for name in names for r in self._conn.execute(f'PRAGMA quick_check("{name}")').fetchall()
                    for line in str(r[0]).splitlines()]
            rows = list(dict.fromkeys(rows)) or ["ok"]
        else:
            rows = [line for r in self._conn.execute("PRAGMA quick_check(3)").fetchall()
                    for line in str(r[0]).splitlines()]
        if rows != ["ok"]:
            found = [r for r in rows if not r.startswith("***")]  # "*** in database main ***" only heads them
            raise LtmCorrupt(self._corrupt("quick_check: " + ("; ".join(found) or "failed")))

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """Close the connection (idempotent)."""
        with self._lock:
            if not self._closed:
                self._conn.close()
                self._closed = True

    def __enter__(self) -> "LtmStore":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"LtmStore({self.path!r}, readonly={self.readonly})"

    @property
    def schema_version(self) -> int:
        """Schema version recorded in the file's ``meta`` table."""
        with self._lock:
            return int(self._conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0])

    def _open_schema(self, migrations: Mapping[int, Callable[[sqlite3.Connection], None]]) -> None:
        has_meta = self._conn.execute(
            "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'meta'"
        ).fetchone()
        row = (
            self._conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
            if has_meta
            else None
        )
        if row is None:
            if self.readonly:
                raise RuntimeError(f"LtmStore: {self.path} is not an LTM store (no schema_version in meta).")
            with self._write() as conn:
                # One statement at a time: executescript() would commit the open transaction first.
                for statement in filter(str.strip, _SCHEMA.split(";")):
                    conn.execute(statement)
                conn.execute(
                    "INSERT OR IGNORE INTO meta (key, value) VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),)
                )
            return
        version = int(row[0])
        if version > SCHEMA_VERSION:
            raise RuntimeError(
                f"LtmStore: {self.path} has schema version {version}, newer than this code's "
                f"{SCHEMA_VERSION}; upgrade isac-arch to read it."
            )
        if version < SCHEMA_VERSION:
            if self.readonly:
                raise RuntimeError(
                    f"LtmStore: {self.path} has schema version {version}, expected {SCHEMA_VERSION}; open it "
                    f"once with readonly=False to migrate it."
                )
            with self._write() as conn:
                for v in range(version, SCHEMA_VERSION):
                    if v not in migrations:
                        raise RuntimeError(
                            f"LtmStore: no migration from schema {v} to {v + 1} for {self.path}; "
                            f"add one to isac_arch.memory.ltm.MIGRATIONS."
                        )
                    migrations[v](conn)
                conn.execute(
                    "UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION),)
                )

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        """One write transaction: ``BEGIN IMMEDIATE`` ... commit, or rollback on error."""
        if self.readonly:
            raise PermissionError(f"LtmStore: {self.path} was opened readonly=True; open it writable to change it.")
        with self._lock:
            self._check_open()
            with self._conn:  # commits on success, rolls back on an exception
                self._conn.execute("BEGIN IMMEDIATE")
                yield self._conn

    @contextmanager
    def _read(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            self._check_open()
            yield self._conn

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"LtmStore: {self.path} is closed.")

    # ------------------------------------------------------------------ writes
    def put(
        self,
        memory: str,
        kind: str,
        *,
        meta: Mapping[str, Any] | None = None,
        arrays: Mapping[str, Any] | None = None,
        label: str | None = None,
        status: str | None = None,
        skill: str | None = None,
        parent: str | None = None,
        request_id: str | None = None,
    ) -> str:
        """Store a new entry and its arrays in one transaction.

        Parameters
        ----------
        memory : {"procedural", "semantic", "episodic"}
        kind : str
            Non-empty.
        meta : dict, optional
            Strict-JSON metadata (no NaN/inf: put those in arrays).
        arrays : dict of str to array-like, optional
            Stored losslessly; object dtypes are refused with ``TypeError``.
        label, skill : str, optional
        status : str, optional
            Default ``"labelled"`` if ``label`` is given, else ``"unlabelled"``.
        parent : str, optional
            Id of an existing entry; ``KeyError`` if it does not exist.
        request_id : str, optional
            The id of the request that asks for this put: a put with an id already stored stores nothing and
            returns the entry that request stored (a retry whose first answer was lost).

        Returns
        -------
        str
            The new id, e.g. ``"ep-000042"``; returned only once the transaction is committed.
        """
        if memory not in MEMORIES:
            raise ValueError(f"LtmStore.put: memory must be one of {MEMORIES}; got {memory!r}.")
        self._check_text("kind", kind)
        for name, value in (("label", label), ("skill", skill), ("parent", parent), ("status", status)):
            if value is not None:
                self._check_text(name, value)
        if status is None:
            status = "unlabelled" if label is None else "labelled"
        meta_json = self._dump_meta("LtmStore.put", meta or {})
        blobs = [(name, array_to_npy(name, value)) for name, value in (arrays or {}).items()]
        for name, _ in blobs:
            self._check_text("array name", name)
        if request_id is not None:
            self._check_text("request_id", request_id)
        now = float(self.clock())
        with self._write() as conn:
            if request_id is not None:
                row = conn.execute("SELECT entry_id FROM put_requests WHERE request_id = ?", (request_id,)).fetchone()
                if row is not None:
                    return str(row[0])
            if parent is not None and conn.execute("SELECT 1 FROM entries WHERE id = ?", (parent,)).fetchone() is None:
                raise KeyError(f"LtmStore.put: parent {parent!r} does not exist in {self.path}; store it first.")
            entry_id = self._next_id(conn, memory)
            conn.execute(
                f"INSERT INTO entries ({_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (entry_id, memory, kind, skill, label, status, now, now, SCHEMA_VERSION, parent, meta_json),
            )
            conn.executemany(
                "INSERT INTO arrays (entry_id, name, schema_version, npy) VALUES (?, ?, ?, ?)",
                [(entry_id, name, SCHEMA_VERSION, blob) for name, blob in blobs],
            )
            if request_id is not None:
                conn.execute("INSERT INTO put_requests (request_id, entry_id) VALUES (?, ?)", (request_id, entry_id))
        return entry_id

    def request_entry(self, request_id: str) -> str | None:
        """The id of the entry the put ``request_id`` stored, or None."""
        with self._read() as conn:
            try:
                row = conn.execute("SELECT entry_id FROM put_requests WHERE request_id = ?", (request_id,)).fetchone()
            except sqlite3.OperationalError:  # a read-only file no process of this version opened for writing yet
                return None
        return None if row is None else str(row[0])

    def relabel(self, entry_id: str, label: str) -> Entry:
        """Set ``label`` and status ``"labelled"``; the old label and status go to ``meta["label_history"]``.

        Returns
        -------
        Entry
            The updated entry, without arrays.
        """
        self._check_text("label", label)
        now = float(self.clock())
        with self._write() as conn:
            old = self._row(conn, entry_id)
            meta = json.loads(old[10])
            history = list(meta.get("label_history", []))
            history.append({"label": old[4], "status": old[5], "changed": now})
            meta["label_history"] = history
            conn.execute(
                "UPDATE entries SET label = ?, status = 'labelled', meta = ?, updated = ? WHERE id = ?",
                (label, self._dump_meta("LtmStore.relabel", meta), now, entry_id),
            )
        return self.get(entry_id, arrays=False)

    def update_meta(self, entry_id: str, patch: Mapping[str, Any]) -> Entry:
        """Shallow-merge ``patch`` into the entry's meta (``meta.update(patch)``) and return the entry."""
        if not isinstance(patch, Mapping):
            raise TypeError(f"LtmStore.update_meta: patch must be a dict; got {type(patch).__name__}.")
        now = float(self.clock())
        with self._write() as conn:
            meta = json.loads(self._row(conn, entry_id)[10])
            meta.update(to_jsonable(patch))
            conn.execute(
                "UPDATE entries SET meta = ?, updated = ? WHERE id = ?",
                (self._dump_meta("LtmStore.update_meta", meta), now, entry_id),
            )
        return self.get(entry_id, arrays=False)

    def update_status(self, entry_id: str, status: str) -> Entry:
        """Set the entry's status (e.g. an execution's outcome) and return the entry."""
        self._check_text("status", status)
        with self._write() as conn:
            self._row(conn, entry_id)
            conn.execute(
                "UPDATE entries SET status = ?, updated = ? WHERE id = ?", (status, float(self.clock()), entry_id)
            )
        return self.get(entry_id, arrays=False)

    def delete(self, entry_id: str) -> None:
        """Delete the entry and its arrays (cascade); entries naming it as parent get ``parent=None``."""
        with self._write() as conn:
            if conn.execute("DELETE FROM entries WHERE id = ?", (entry_id,)).rowcount == 0:
                raise KeyError(_NO_ENTRY.format(id=entry_id, path=self.path))

    # ------------------------------------------------------------------ reads
    def get(self, entry_id: str, *, arrays: bool = True, skip_prefix: str | None = None) -> Entry:
        """The entry ``entry_id``, with its arrays unless ``arrays=False`` (those whose names begin with
        ``skip_prefix`` left out); ``KeyError`` if unknown."""
        with self._read() as conn:
            entry = self._entry(self._row(conn, entry_id))
            if arrays:
                skip = skip_prefix or ""
                # substr, not LIKE: a prefix such as "png_" holds LIKE's wildcard _
                rows = conn.execute(
                    "SELECT name, npy FROM arrays WHERE entry_id = ? AND (? = '' OR substr(name, 1, length(?)) != ?) "
                    "ORDER BY name", (entry_id, skip, skip, skip)
                ).fetchall()
                entry.arrays = {name: npy_to_array(blob) for name, blob in rows}
        return entry

    def __contains__(self, entry_id: object) -> bool:
        with self._read() as conn:
            return conn.execute("SELECT 1 FROM entries WHERE id = ?", (entry_id,)).fetchone() is not None

    def list(
        self,
        *,
        memory: str | None = None,
        kind: str | None = None,
        label: str | None = None,
        status: str | None = None,
        skill: str | None = None,
        parent: str | None = None,
        person: str | None = None,
        limit: int | None = None,
        newest_first: bool = False,
        meta: bool = True,
    ) -> list[Entry]:
        """Entries matching every given filter, without arrays (``array_names`` is filled).

        Ordered by creation (oldest first unless ``newest_first``), at most ``limit`` of them. With
        ``meta=False`` each entry's ``meta`` is ``{}`` (a listing that shows none need not read and parse it).
        ``person``: only entries whose ``meta["person"]`` is it (who taught them: ``isac teach --by``).
        """
        where, params = self._where(memory=memory, kind=kind, label=label, status=status, skill=skill, parent=parent,
                                    person=person)
        order = "DESC" if newest_first else "ASC"
        columns = _COLUMNS if meta else _COLUMNS.replace(", meta", ", '{}'")
        sql = f"SELECT {columns}, {_ARRAY_NAMES} FROM entries{where} ORDER BY created {order}, id {order}"
        if limit is not None:
            if isinstance(limit, bool) or not isinstance(limit, int) or limit < 0:
                raise ValueError(f"LtmStore.list: limit must be an int >= 0 or None; got {limit!r}.")
            sql += " LIMIT ?"
            params.append(limit)
        with self._read() as conn:
            return [self._entry(row) for row in conn.execute(sql, params).fetchall()]

    def count(
        self,
        *,
        memory: str | None = None,
        kind: str | None = None,
        label: str | None = None,
        status: str | None = None,
        skill: str | None = None,
        person: str | None = None,
    ) -> int:
        """Number of entries matching every given filter (all entries by default)."""
        where, params = self._where(memory=memory, kind=kind, label=label, status=status, skill=skill, person=person)
        with self._read() as conn:
            return int(conn.execute(f"SELECT count(*) FROM entries{where}", params).fetchone()[0])

    def integrity_check(self) -> str:
        """``PRAGMA integrity_check`` plus ``PRAGMA foreign_key_check``: ``"ok"`` when the file is sound."""
        with self._read() as conn:
            result = "\n".join(str(r[0]) for r in conn.execute("PRAGMA integrity_check").fetchall())
            orphans = conn.execute("PRAGMA foreign_key_check").fetchall()
        if orphans:
            result += "\n" + "\n".join(f"foreign key violation: table {t} rowid {r} -> {p}" for t, r, p, _ in orphans)
        return result

    # ------------------------------------------------------------------ internals
    def _row(self, conn: sqlite3.Connection, entry_id: str) -> tuple[Any, ...]:
        row = conn.execute(
            f"SELECT {_COLUMNS}, {_ARRAY_NAMES} FROM entries WHERE id = ?", (entry_id,)
        ).fetchone()
        if row is None:
            raise KeyError(_NO_ENTRY.format(id=entry_id, path=self.path))
        return row

    @staticmethod
    def _entry(row: tuple[Any, ...]) -> Entry:
        names = tuple(sorted(row[11].split("\x1f"))) if row[11] else ()
        meta = json.loads(row[10])
        return Entry(*row[:10], meta=meta, array_names=names, _parsed_meta=meta)

    @staticmethod
    def _next_id(conn: sqlite3.Connection, memory: str) -> str:
        key = f"next_id.{memory}"
        conn.execute("INSERT OR IGNORE INTO meta (key, value) VALUES (?, '1')", (key,))
        n = int(conn.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()[0])
        conn.execute("UPDATE meta SET value = ? WHERE key = ?", (str(n + 1), key))
        return f"{ID_PREFIX[memory]}-{n:06d}"

    @staticmethod
    def _where(**filters: str | None) -> tuple[str, list[Any]]:
        if filters.get("memory") is not None and filters["memory"] not in MEMORIES:
            raise ValueError(f"LtmStore: memory must be one of {MEMORIES} or None; got {filters['memory']!r}.")
        given = [(k, v) for k, v in filters.items() if v is not None]
        if not given:
            return "", []
        return " WHERE " + " AND ".join(f"{_COLUMN_OF.get(k, k)} = ?" for k, _ in given), [v for _, v in given]

    @staticmethod
    def _check_text(name: str, value: Any) -> None:
        if not isinstance(value, str) or not value:
            raise ValueError(f"LtmStore: {name} must be a non-empty str; got {value!r}.")

    @staticmethod
    def _dump_meta(owner: str, meta: Mapping[str, Any]) -> str:
        if not isinstance(meta, Mapping):
            raise TypeError(f"{owner}: meta must be a dict; got {type(meta).__name__}.")
        check_jsonable(owner, "meta", meta)
        try:
            return json.dumps(to_jsonable(meta), allow_nan=False, sort_keys=True)
        except ValueError:
            raise ValueError(
                f"{owner}: meta contains NaN or infinity, which strict JSON cannot hold; put such numbers "
                f"in arrays (stored losslessly) or replace them with None."
            ) from None
