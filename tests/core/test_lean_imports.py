"""Each agent imports only what it uses (issue #26): MuJoCo, Pinocchio, scikit-learn, SciPy, OpenCV and
pytesseract only where they are used, and only when they are first needed.

Three checks, each in processes of their own (a fresh interpreter knows nothing this one imported):

- every agent's module, imported alone (what the supervisor pays to check the agents' classes), loads none
  of them: ``sys.modules`` of a fresh ``.venv/bin/python`` after the import;
- every agent that has no use for them at rest carries none after its ``setup()``: the native libraries
  mapped in its process (``/proc/<pid>/maps``) in a real group that came up (pytesseract is pure Python
  and maps nothing: it is seen by the import check only);
- ``isac --help`` and ``isac ps`` load none of them, nor the skills' learning code.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib

import pytest

from isac_arch.bench.footprint import HEAVY, descendants, heavy_mapped, module_import
from isac_arch.config import DEFAULT_CONFIG

pytestmark = pytest.mark.slow

AGENTS = tomllib.loads(DEFAULT_CONFIG.read_text())["agents"]

#: what an agent's module still loads at import, and whose change it waits for: each is a strict xfail, so
#: the test says when it is fixed (then remove the entry)
IMPORT_KNOWN: dict[str, str] = {}
#: the agents that use none of the heavy modules at rest (the arm does: its physics is its work)
LIGHT_AT_REST = ("ltm", "stm", "wms", "goal", "speech", "executive", "rehearsal", "routine", "encoder")
SETUP_KNOWN: dict[str, str] = {}


def _params(names, known):
    return [pytest.param(n, marks=pytest.mark.xfail(strict=True, reason=known[n])) if n in known else n
            for n in names]


@pytest.mark.parametrize("agent", _params(list(AGENTS), IMPORT_KNOWN))
def test_an_agents_module_alone_loads_no_heavy_module(agent):
    module = AGENTS[agent]["module"]
    r = module_import(module)
    assert "error" not in r, r.get("error")
    assert r["heavy"] == [], f"importing {module} loads {r['heavy']} (largest imports: {r['largest']})"


@pytest.fixture(scope="module")
def whole_group(tmp_path_factory):
    """Every agent (the speech agent too), each in a process of its own whatever the default layout shares, forked
    from the fork server as by default (it has imported the framework only): what a process maps is then what its
    one agent loaded. (The fork server's other setting, tests/core/test_fork_server.py.)"""
    from isac_arch.testing import running_group

    alone = {f"agents.{a}.process": a for a in AGENTS}
    with running_group(tmp_path_factory.mktemp("lean"), agents="all", overrides=alone) as g:
        yield g, g.ps()


@pytest.mark.parametrize("agent", _params(list(LIGHT_AT_REST), SETUP_KNOWN))
def test_an_agent_after_its_setup_maps_no_heavy_library(whole_group, agent):
    g, ps = whole_group
    pids = {a["name"]: a["pid"] for a in ps["agents"]}
    if agent not in pids:
        pytest.skip(f"{agent} is not in the default group")
    pid = pids[agent]
    mates = sorted(n for n, p in pids.items() if p == pid and n != agent)
    if any(m not in LIGHT_AT_REST for m in mates):
        pytest.skip(f"{agent} shares its process with {mates}, which may use them")
    assert heavy_mapped(pid) == [], f"{agent} (pid {pid}, with {mates}) maps {heavy_mapped(pid)}"
    for child in descendants(pid):  # the speech agent's decoder: pocketsphinx, and nothing else heavy
        assert heavy_mapped(child) == [], f"{agent}'s child process {child} maps {heavy_mapped(child)}"


def test_the_heavy_libraries_are_seen_where_they_are_used(whole_group):
    """The check above can fail: the arm's process maps MuJoCo (its physics)."""
    g, ps = whole_group
    pids = {a["name"]: a["pid"] for a in ps["agents"]}
    assert "mujoco" in heavy_mapped(pids["actuator"])


_LEARNING = (*HEAVY, "isac_handwriting.models", "isac_skill_writing.recognition", "isac_skill_writing.skill")


def _cli_modules(*args: str, skills: bool = False) -> list[str]:
    """The modules of the learning stack ``isac ARGS`` imported (``skills``: and any module of a skill)."""
    pick = (f"m in {_LEARNING!r}" + (" or m.startswith(('isac_skill', 'isac_handwriting'))" if skills else ""))
    code = ("import atexit, json, sys\n"
            f"atexit.register(lambda: sys.stderr.write('@@' + json.dumps(sorted(m for m in list(sys.modules) "
            f"if {pick})) + '\\n'))\n"
            f"sys.argv = ['isac', *{list(args)!r}]\n"
            "from isac_arch.cli.main import main\n"
            "main()\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("@@")]
    assert lines, f"isac {' '.join(args)} printed no module list (exit {r.returncode}):\n{r.stderr[-2000:]}"
    return json.loads(lines[-1][2:])


def test_isac_help_loads_no_learning_stack():
    assert _cli_modules("--help") == []


def test_isac_ps_loads_no_learning_stack_nor_any_skill(whole_group):
    g, _ = whole_group  # a core verb: the app is built with that verb alone (isac_arch.cli.main.get_app)
    assert _cli_modules("ps", "--config", str(g.config_path), skills=True) == []


@pytest.mark.parametrize("how", ["module", "script"])
def test_a_process_spawned_by_the_cli_does_not_import_the_cli(how):
    """multiprocessing's spawn runs the parent's main module again in each child, as ``__mp_main__``: from
    ``python -m isac_arch.cli.main up`` the module itself, from the ``isac`` script the script (which imports
    ``app``). Done here as spawn does it: an agent's process must get none of typer, rich or the verbs."""
    fixup = ("runpy.run_module('isac_arch.cli.main', run_name='__mp_main__', alter_sys=True)" if how == "module"
             else "exec('import sys\\nfrom isac_arch.cli.main import app\\nif __name__ == \"__main__\":\\n"
                  "    sys.exit(app())', {'__name__': '__mp_main__'})")
    code = (f"import json, runpy, sys\n{fixup}\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('typer', 'rich', 'click') "
            "or m.startswith(('isac_arch.cli.', 'isac_skill', 'isac_handwriting')) and m != 'isac_arch.cli.main')))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(r.stdout.strip().splitlines()[-1]) == []


def test_the_speech_decoder_starts_with_the_first_sound(whole_group, tmp_path):
    """The speech agent carries no decoder process until sound comes (issue 26: it is 55-85 MB, a quarter of
    the group at rest); the first utterance starts it, and is decoded and answered (a real recording of a
    person, pocketsphinx-testdata's "go forward ten meters": no command of the grammar, so nothing to ask)."""
    import numpy as np
    from pathlib import Path

    from isac_arch.speech.audio import wav_bytes

    g, ps = whole_group
    pid = next(a["pid"] for a in ps["agents"] if a["name"] == "speech")

    def decoders():  # the agent's children but multiprocessing's resource tracker
        return [c for c in descendants(pid)
                if "resource_tracker" not in Path(f"/proc/{c}/cmdline").read_bytes().decode(errors="replace")]

    assert decoders() == []
    raw = Path("/usr/share/pocketsphinx/test/data/goforward.raw")
    wav = tmp_path / "goforward.wav"
    wav.write_bytes(wav_bytes(np.fromfile(raw, "<i2")))
    r = g.cli("say", "--audio", str(wav), "--timeout", "60", check=False)
    assert "Traceback" not in r.stderr and (r.stdout + r.stderr).strip(), (r.stdout, r.stderr)
    assert "heard" in r.stdout + r.stderr, (r.stdout, r.stderr)
    assert len(decoders()) == 1
    state = g.request("speech.query", "state").data
    assert state["decoder"] == "ready", state


def test_after_work_each_process_carries_what_its_work_used_and_no_opengl(whole_group, tmp_path):
    """After a teaching and a command (issue 26's cost after work; last in this file, since it works the
    group): the arm's process took what teaching uses (Pinocchio for the teacher's hand, SciPy's
    interpolation) but no scikit-learn (the teacher compares pen paths, numpy only); the rehearsal loaded MuJoCo
    for its simulation, the routine loop only Pinocchio; no process loads OpenGL until a picture is asked for:
    then the arm's process loads it, and the picture is a real one."""
    g, ps = whole_group
    g.cli("teach", "0")
    r = g.cli("say", "write 0")
    assert "done" in r.stdout, r.stdout
    pids = {a["name"]: a["pid"] for a in g.ps()["agents"]}
    mapped = {n: heavy_mapped(p) for n, p in pids.items()}
    assert "pinocchio" in mapped["actuator"] and "sklearn" not in mapped["actuator"], mapped["actuator"]
    assert "mujoco" in mapped["rehearsal"], mapped  # its private simulation
    # the routine loop's kinematic model reads what MuJoCo compiled of the body from the cache the arm's first
    # teaching filled (isac_arch.body.kinematics.mujoco_compiled): no MuJoCo of its own
    assert "mujoco" not in mapped["routine"] and "pinocchio" in mapped["routine"], mapped["routine"]
    assert [n for n, m in mapped.items() if "opengl" in m] == [], mapped
    out = tmp_path / "arm.png"
    g.cli("render", str(out))
    assert "opengl" in heavy_mapped(pids["actuator"])
    import cv2

    img = cv2.imread(str(out))
    assert img is not None and img.std() > 10, "the render is blank"
