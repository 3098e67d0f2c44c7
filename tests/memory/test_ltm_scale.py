"""Long-term memory lookups that must not grow with the memory (issue 26): each is an index scanned in order,
with no sort of every entry; a listing that shows no meta reads none. Real SQLite files."""

import sqlite3

import pytest

from isac_arch.memory.ltm import _ARRAY_NAMES, _COLUMNS, LtmCorrupt, LtmStore

RETRIEVAL = (f"SELECT {_COLUMNS}, {_ARRAY_NAMES} FROM entries WHERE memory = ? AND kind = ? AND skill = ? AND "
             "label = ? AND status = ? ORDER BY created DESC, id DESC LIMIT 1")


def _plan(path, sql, n):
    with sqlite3.connect(path) as c:
        return [r[3] for r in c.execute("EXPLAIN QUERY PLAN " + sql, ["x"] * n)]


def test_the_executives_retrieval_and_the_ordered_listings_read_an_index_in_order(tmp_path):
    path = tmp_path / "ltm.sqlite"
    with LtmStore(path) as s:
        for i in range(30):
            ep = s.put("episodic", "demonstration", meta={"i": i}, label=str(i % 3), skill="writing")
            s.put("procedural", "behaviour_model", meta={"i": i}, label=str(i % 3), skill="writing", parent=ep)
        newest = s.list(memory="procedural", kind="behaviour_model", skill="writing", label="1", status="labelled",
                        newest_first=True, limit=1)
        assert [e.meta["i"] for e in newest] == [28]  # the newest model of label 1
    plan = _plan(path, RETRIEVAL, 5)
    assert any("entries_lookup" in p for p in plan) and not any("TEMP B-TREE" in p for p in plan), plan
    for sql, n in ((f"SELECT {_COLUMNS} FROM entries ORDER BY created, id", 0),
                   (f"SELECT {_COLUMNS} FROM entries WHERE memory = ? AND kind = ? ORDER BY created, id", 2)):
        assert not any("TEMP B-TREE" in p for p in _plan(path, sql, n)), sql


def test_a_file_made_before_the_indexes_gets_them_when_opened_for_writing(tmp_path):
    path = tmp_path / "ltm.sqlite"
    with LtmStore(path) as s:
        s.put("episodic", "demonstration", meta={})
    with sqlite3.connect(path) as c:
        for name in ("entries_lookup", "entries_memory_kind_created", "entries_created"):
            c.execute(f"DROP INDEX {name}")
    with LtmStore(path, readonly=True) as s:  # a reader changes nothing
        assert s.count() == 1
    with sqlite3.connect(path) as c:
        assert not c.execute("SELECT name FROM sqlite_master WHERE name = 'entries_lookup'").fetchall()
    LtmStore(path).close()
    with sqlite3.connect(path) as c:
        names = {r[0] for r in c.execute("SELECT name FROM sqlite_master WHERE type = 'index'")}
    assert {"entries_lookup", "entries_memory_kind_created", "entries_created"} <= names


def test_a_listing_without_meta_has_every_other_field(tmp_path):
    with LtmStore(tmp_path / "ltm.sqlite") as s:
        s.put("episodic", "demonstration", meta={"big": list(range(100))}, arrays={"theta": [[1.0, 2.0]]}, label="4")
        full, bare = s.list()[0], s.list(meta=False)[0]
    assert full.meta["big"][-1] == 99 and bare.meta == {}
    assert {**full.to_dict(), "meta": {}} == bare.to_dict() and bare.array_names == ("theta",)


def _damaged_in_the_middle(path):
    """A store of a few hundred pages (its arrays' blocks most of them), one page in the middle overwritten."""
    import numpy as np

    with LtmStore(path) as store:
        for i in range(40):
            store.put("episodic", "demonstration", meta={"i": i}, arrays={"theta": np.full((300, 7), float(i))})
    middle = (path.stat().st_size // 4096 // 2) * 4096
    with open(path, "r+b") as f:
        f.seek(middle)
        f.write(bytes(range(256)) * 16)


def test_the_tables_check_leaves_the_arrays_to_the_read_that_lands_on_a_damaged_block(tmp_path):
    # what the LTM agent opens a file larger than FULL_CHECK_MAX_MB with: every table but the arrays' checked
    path = tmp_path / "ltm.sqlite"
    _damaged_in_the_middle(path)
    with pytest.raises(LtmCorrupt):  # checked whole, it is refused at once
        LtmStore(path, readonly=True)
    with LtmStore(path, readonly=True, check="tables") as store:
        listed = store.list(meta=False)
        assert len(listed) == 40
        damaged = []
        for e in listed:
            try:
                store.get(e.id)
            except sqlite3.DatabaseError:
                damaged.append(e.id)
        assert damaged  # found by the read, as sqlite3.DatabaseError (the agent then degrades as at open)
