"""Issue 27: a group's port is remembered for its folder. After ``isac up --port 7913`` in a folder, a plain
``isac ps`` there looked on the config's port (7447) and exited 1, while from another folder the registry of
running groups found it. The supervisor here is this test's process (a pidfile and a registry entry naming it,
as a running supervisor writes them): no group needs to start to show where the CLI looks."""

from __future__ import annotations

import json
import os
from pathlib import Path

from isac_arch.cli import common
from isac_arch.supervisor import _proc_start_time


def _as_if_up(folder: Path, run_dir: Path, port: int) -> None:
    """What ``isac up --port PORT`` run in ``folder`` leaves: its pidfile there, its entry in the registry."""
    me = {"pid": os.getpid(), "start_time": _proc_start_time(os.getpid())}
    data = folder / "isac-data"
    data.mkdir(parents=True)
    (data / "group-isac.json").write_text(json.dumps({**me, "robot": "isac", "token": "t"}))
    run_dir.mkdir(parents=True)
    (run_dir / f"group-isac-{os.getpid()}.json").write_text(json.dumps({
        **me, "robot": "isac", "data_dir": str(data.resolve()), "ltm": str((data / "ltm.sqlite").resolve()),
        "credential_file": "", "config": None, "cwd": str(folder), "listen": [f"tcp/127.0.0.1:{port}"],
        "connect": [f"tcp/127.0.0.1:{port}"], "host": None}))


def test_a_plain_verb_in_the_groups_folder_finds_it_on_its_port(tmp_path, monkeypatch):
    for k in [k for k in os.environ if k.startswith("ISAC__") or k == "ISAC_CONFIG"]:
        monkeypatch.delenv(k)
    monkeypatch.setenv("ISAC_RUN_DIR", str(tmp_path / "run"))
    folder, elsewhere = tmp_path / "here", tmp_path / "elsewhere"
    _as_if_up(folder, tmp_path / "run", 7913)
    elsewhere.mkdir()
    common.OPTIONS.config = common.OPTIONS.port = common.OPTIONS.robot = common.OPTIONS.body = None
    for cwd in (folder, elsewhere):  # the same folder, as from another one
        monkeypatch.chdir(cwd)
        cfg = common.get_config()
        assert common.client_endpoints(cfg) == ["tcp/127.0.0.1:7913"], (cwd, cfg.zenoh.listen)
    # a port named on purpose is taken as it is
    monkeypatch.chdir(folder)
    common.OPTIONS.port = 7447
    try:
        assert common.client_endpoints(common.get_config()) == ["tcp/127.0.0.1:7447"]
    finally:
        common.OPTIONS.port = None
