"""Who is teaching (issue 28): ``isac teach ITEM --by NAME`` travels to the episode and its models, the folder
remembers it, ``isac memory ls --by NAME`` lists that person's entries and no one else's."""

from __future__ import annotations

import json

import pytest

from isac_arch.cli.arm import PERSON_FILE, check_person
from isac_arch.memory.ltm import LtmStore

pytestmark = pytest.mark.slow

AGENTS = ["ltm", "stm", "wms", "actuator", "routine", "encoder", "executive"]


def _ls(g, *args: str) -> list[dict]:
    return json.loads(g.cli("memory", "ls", "--json", *args).stdout)["entries"]


def test_a_teaching_carries_its_person_to_the_episode_and_model_and_the_folder_remembers_them(group_factory):
    with group_factory(agents=AGENTS, overrides={"agents.actuator.params.pacing": "fast"}) as g:
        ana = json.loads(g.cli("teach", "3", "--by", "ana", "--json").stdout)
        assert ana["person"] == "ana" and ana["result"] in ("model_learned", "label_needed")
        assert json.loads(g.cfg.data_path(PERSON_FILE).read_text())["person"] == "ana"
        # a plain teach in the same folder teaches as ana; then bo teaches one
        again = json.loads(g.cli("teach", "4", "--json").stdout)
        assert again["person"] == "ana"
        bo = json.loads(g.cli("teach", "5", "--by", "bo", "--json").stdout)
        assert bo["person"] == "bo"
        # --by '' forgets: the next teaching has no person
        none = json.loads(g.cli("teach", "6", "--by", "", "--json").stdout)
        assert "person" not in none

        mine = _ls(g, "--by", "ana")
        ids = {e["id"] for e in mine}
        assert {ana["episode"], again["episode"]} <= ids and bo["episode"] not in ids and none["episode"] not in ids
        assert all(e["meta"]["person"] == "ana" for e in mine)
        models = [e for e in mine if e["kind"] == "behaviour_model"]
        assert {m["parent"] for m in models} == {ana["episode"], again["episode"]}
        assert {e["id"] for e in _ls(g, "--by", "bo", "--kind", "episodic")} == {bo["episode"]}
        assert _ls(g, "--by", "cy") == []
        # the table filters alike
        table = g.cli("memory", "ls", "--by", "bo").stdout
        assert bo["episode"] in table and ana["episode"] not in table

    # the real LTM file says the same, read without the group
    with LtmStore(g.cfg.paths.ltm, readonly=True) as store:
        assert {e.id for e in store.list(person="ana", memory="episodic")} == {ana["episode"], again["episode"]}
        assert store.count(person="bo") == len(_entries_of(store, bo["episode"]))
        assert store.get(none["episode"], arrays=False).meta.get("person") is None


def _entries_of(store: LtmStore, episode: str) -> list[str]:
    """The episode, its models and their semantic labels."""
    models = [m.id for m in store.list(parent=episode)]
    labels = [s.id for m in models for s in store.list(parent=m)]
    return [episode, *models, *labels]


@pytest.mark.parametrize("bad", ["x" * 41, "ana\n", " ana", "a\tb", "\x07"])
def test_a_bad_name_is_refused_saying_what_a_name_is(bad):
    with pytest.raises(ValueError, match="short printable name"):
        check_person(bad)


def test_the_cli_refuses_a_bad_name_before_anything_is_kept(tmp_path):
    import subprocess
    import sys

    from isac_arch.testing import write_config

    cfg = write_config(tmp_path / "isac.toml", data_dir=tmp_path / "data")
    for verb in (["teach", "3"], ["memory", "ls"]):
        r = subprocess.run([sys.executable, "-m", "isac_arch.cli.main", *verb, "--by", "a\nb", "--config", str(cfg)],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, r.stderr
        assert "short printable name" in r.stderr and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "data" / PERSON_FILE).exists()
