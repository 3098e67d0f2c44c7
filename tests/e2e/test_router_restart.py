"""The router's host going away and coming back (issue 29): another host's router that also serves
``group.query`` (every supervisor serves it) is reached again from the new router.

Zenoh 1.10.2 loses it when the leaving router *undeclares* its own ``group.query`` queryable while the link is
up (docs/multi-host.md, "The router's host coming back"); a supervisor therefore closes its router session as a
whole. Here on loopback, without network namespaces: a real group (its supervisor, the router), and a bare Zenoh
router in this process joined to it with the group's login, as the arm host's router joins, serving
``group.query`` itself. The group is stopped (`isac down`) and started again; the new router must reach it.
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
import zenoh

from isac_arch import credential
from isac_arch.blackboard import open_session
from isac_arch.config import load_config
from isac_arch.testing import free_port, patience, write_config

CLI = [sys.executable, "-m", "isac_arch.cli.main"]
KEY = "isac/isac/group/query"
pytestmark = pytest.mark.slow


def _isac(*args: str) -> None:
    r = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=180 * patience())
    assert r.returncode == 0, (args, r.stdout[-2000:], r.stderr[-2000:])


def _repliers(cfg) -> set[str]:
    s = open_session(cfg)
    try:
        return {r.ok.payload.to_string() for r in s.get(KEY, payload=b"", timeout=3.0, target=zenoh.QueryTarget.ALL,
                                                        consolidation=zenoh.ConsolidationMode.NONE)
                if r.ok is not None and r.ok.payload.to_string() == "joined"}
    finally:
        s.close()


def _joined(cfg, what: str) -> None:
    deadline = time.monotonic() + 60 * patience()  # a guard, not a measure: the other router reconnects by itself
    while "joined" not in _repliers(cfg):
        assert time.monotonic() < deadline, f"the joined router's group.query was not reached {what}"
        time.sleep(0.5)


def test_a_router_that_joined_is_reached_again_after_the_group_restarts(tmp_path):
    port = free_port()
    path = write_config(tmp_path / "c.toml", data_dir=tmp_path / "data", port=port, agents=["wms"])
    other = write_config(tmp_path / "o.toml", data_dir=tmp_path / "other", port=port, agents=["wms"])
    _isac("up", "--detach", "--config", str(path))
    joined = None
    try:
        cfg = load_config(path)
        ocfg = load_config(other)
        credential.import_login(ocfg, credential.export_login(cfg, "group"))
        upstream = [f"tcp/127.0.0.1:{port}"]
        ocfg = credential.prepare(ocfg, router=True, connect=upstream)
        zc = ocfg.zenoh.model_copy(update={"listen": [f"unixsock-stream/{tmp_path / 'o.sock'}"], "connect": upstream})
        joined = open_session(ocfg.model_copy(update={"zenoh": zc}), role="router")
        q = joined.declare_queryable(KEY, lambda query: query.reply(KEY, "joined"))
        _joined(cfg, "at first")
        _isac("down", "--config", str(path))
        _isac("up", "--detach", "--config", str(path))
        _joined(cfg, "after the group was stopped and started again")
        q.undeclare()
    finally:
        subprocess.run([*CLI, "down", "--config", str(path)], capture_output=True, timeout=120)
        if joined is not None:
            joined.close()
