"""A corrupt LTM file is found when it is opened, and the LTM agent says so and stays up refusing writes; a
put retried with its request id stores nothing new. Real SQLite files, corrupted on disk; real groups."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from isac_arch.memory.ltm import LtmCorrupt, LtmStore
from isac_arch.testing import patience, write_config


def _corrupt_file(path: Path) -> None:
    """A store of a few hundred pages, then one page in the middle overwritten with garbage."""
    with LtmStore(path) as store:
        for i in range(40):
            store.put("episodic", "demonstration", meta={"i": i}, arrays={"theta": np.full((300, 7), float(i))})
    assert not Path(f"{path}-wal").exists() or Path(f"{path}-wal").stat().st_size == 0  # checkpointed on close
    size = path.stat().st_size
    page = 4096
    middle = (size // page // 2) * page
    with open(path, "r+b") as f:
        f.seek(middle)
        f.write(bytes(range(256)) * (page // 256))


def test_a_page_overwritten_in_the_middle_is_found_at_open(tmp_path):
    path = tmp_path / "ltm.sqlite"
    _corrupt_file(path)
    for readonly in (False, True):
        with pytest.raises(LtmCorrupt) as ei:
            LtmStore(path, readonly=readonly)
        msg = str(ei.value)
        assert "\n" not in msg and f"LTM file {path} is corrupt" in msg and "restore a backup" in msg


def test_a_retried_put_returns_the_entry_it_stored(tmp_path):
    with LtmStore(tmp_path / "ltm.sqlite") as store:
        a = store.put("episodic", "demonstration", meta={"n": 1}, request_id="req-1")
        b = store.put("episodic", "demonstration", meta={"n": 1}, request_id="req-1")
        c = store.put("episodic", "demonstration", meta={"n": 1}, request_id="req-2")
        assert a == b != c and store.count() == 2 and store.request_entry("req-1") == a
        store.delete(a)  # the request's record goes with its entry
        assert store.request_entry("req-1") is None


def _isac(*args: str, cfg: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "isac_arch.cli.main", *args, "--config", str(cfg)],
                          capture_output=True, text=True, timeout=180 * patience(),
                          env={**os.environ, "COLUMNS": "400"})


def test_the_ltm_agent_reports_a_corrupt_file_and_stays_up_refusing_writes(tmp_path):
    from isac_arch.testing import running_group

    data = tmp_path / "isac-data"
    data.mkdir(parents=True)
    _corrupt_file(data / "ltm.sqlite")
    before = (data / "ltm.sqlite").read_bytes()
    with running_group(tmp_path / "group", agents=["ltm", "wms"], data_dir=data) as g:
        g.wait_until(lambda: (g.agent("ltm")["problem"] or "").startswith("LTM file"), 60, "ps shows the problem")
        line = g.agent("ltm")["problem"]
        assert "is corrupt" in line and "\n" not in line
        r = g.request("ltm.query", "put", {"memory": "episodic", "kind": "demonstration", "meta": {}})
        assert not r.ok and r.error == f"ltm.query put: refused: {line}"
        r = g.request("ltm.query", "integrity", {})
        assert r.ok and r.data["ok"] is False and r.data["result"] == line
        ps = g.cli("ps")
        assert f"ltm: {line}" in ps.stdout.replace("\n", "") or f"ltm: {line}" in ps.stdout
        a = g.agent("ltm")
        assert a["alive"] and a["state"] == "alive" and a["restarts"] == 0  # up, not a crash loop
    assert (data / "ltm.sqlite").read_bytes() == before  # nothing written to it
    assert "ltm_corrupt" in g.log_path.read_text() and line in g.log_path.read_text()


def test_isac_up_shows_the_corrupt_file(tmp_path):
    cfg = write_config(tmp_path / "c.toml", data_dir=tmp_path / "data", agents=["ltm"])
    (tmp_path / "data").mkdir()
    _corrupt_file(tmp_path / "data" / "ltm.sqlite")
    r = _isac("up", "--detach", cfg=cfg)
    try:
        assert r.returncode == 0, r.stderr
        assert f"ltm: LTM file {tmp_path / 'data' / 'ltm.sqlite'} is corrupt" in r.stdout, r.stdout
    finally:
        assert _isac("down", cfg=cfg).returncode == 0


def test_a_retried_put_through_the_agent_is_stored_once(group_factory):
    with group_factory(agents=["ltm"]) as g:
        changed = g.listen("ltm/changed")
        args = {"memory": "episodic", "kind": "demonstration", "meta": {"i": 1}, "request_id": "teach-42"}
        first = g.request("ltm.query", "put", args, arrays={"theta": np.ones((5, 7))})
        again = g.request("ltm.query", "put", args, arrays={"theta": np.ones((5, 7))})
        assert first.ok and again.ok and first.data["id"] == again.data["id"]
        assert first.data["duplicate"] is False and again.data["duplicate"] is True
        assert g.request("ltm.query", "count", {}).data["count"] == 1
        ev = g.wait_for(lambda m: True, 10, inbox=changed)
        assert ev.payload.name == "stored" and ev.payload.request_id == "teach-42"
        # the client gives every put its own id: two calls are two entries
        from isac_arch.memory.client import LtmClient
        c = LtmClient(g.bb)
        assert c.put("episodic", "demonstration", meta={}) != c.put("episodic", "demonstration", meta={})
        assert g.request("ltm.query", "count", {}).data["count"] == 3
