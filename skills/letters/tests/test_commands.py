"""The generic command lines reach the letters (issue 17): ``isac demo --letters`` runs the letters skill's demo
(entry point ``isac_arch.demos``), ``isac bench labelling|writing --data FILE`` on a file of letters runs the
letters' benches (the bench whose labels hold the file's: ``isac_arch.bench.registry.for_labels``). Each case
stops at a refusal of the command that was chosen, so nothing here starts a group or moves the arm; what the
commands measure is the benches' own."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest
from isac_skill_letters.teacher import DEFAULT_LETTERS

from isac_arch.bench.registry import all_benchmarks, for_labels
from isac_arch.cli import common
from isac_arch.cli.main import app


def isac(capsys, *args: str) -> tuple[int, str, str]:
    """Run ``isac ARGS`` in this process: its exit status, stdout and stderr."""
    common.OPTIONS.config = common.OPTIONS.port = common.OPTIONS.robot = None
    with pytest.raises(SystemExit) as ei:
        app(args=list(args))
    out, err = capsys.readouterr()
    return (0 if ei.value.code is None else ei.value.code), out, err


def one_line(capsys, *args: str) -> str:
    """A usage error: exit 2, one line on stderr that starts with ``error:``, no traceback."""
    status, out, err = isac(capsys, *args)
    lines = [ln for ln in err.strip().splitlines() if ": running `isac bench " not in ln]  # which bench ran
    assert status == 2 and len(lines) == 1 and lines[0].startswith("error: "), (args, status, out, err)
    assert "Traceback" not in out + err
    return lines[0]


def _records(labels: str) -> list[dict]:
    """One shipped letter (held-out writers) of each of ``labels``."""
    with gzip.open(DEFAULT_LETTERS, "rt") as fh:
        recs = [json.loads(line) for line in fh if line.strip()]
    return [next(r for r in recs if r["label"] == ch) for ch in labels]


def _file(path: Path, recs: list[dict]) -> Path:
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    return path


def test_the_bench_for_a_file_is_the_one_that_knows_its_labels():
    specs = all_benchmarks()
    assert for_labels("labelling", set("0123456789"), specs).name == "labelling"
    assert for_labels("writing", {"7"}, specs).name == "writing"
    assert for_labels("labelling", set("ABCZ"), specs).name == "letters-labelling"
    assert for_labels("writing", set("robot"), specs).name == "letters-writing"
    assert for_labels("labelling", {"A", "7"}, specs) is None  # no one bench knows both
    assert for_labels("labelling", {"+"}, specs) is None
    assert for_labels("teaching", set("ABC"), specs) is None  # the letters serve labelling and writing only


def test_bench_labelling_and_writing_on_letters_refuse_in_one_line(capsys, tmp_path):
    caps, small = _file(tmp_path / "caps.jsonl", _records("ISAC")), _file(tmp_path / "small.jsonl", _records("robt"))
    plus = _file(tmp_path / "plus.jsonl", [{**_records("A")[0], "label": "+"}])
    mixed = _file(tmp_path / "mixed.jsonl", [_records("A")[0], {**_records("b")[0], "label": "7"}])
    cases = {
        # the letters' benches were chosen: an option only the digits' bench takes is refused in their name
        ("bench", "labelling", "--data", str(caps), "--by-writer"): "`isac bench letters-labelling`, which has no "
                                                                    "--by-writer",
        ("bench", "writing", "--data", str(small), "--limit", "3"): "`isac bench letters-writing`, which has no "
                                                                   "--limit",
        # ... and their own refusals are one line too
        ("bench", "labelling", "--data", str(caps), "--limit", "0"): "--limit must be at least 1",
        ("bench", "writing", "--data", str(small), "--pacing", "slow"): "--pacing is fast or realtime",
        ("bench", "letters-writing", "--data", str(caps), "--words", "robot"): "has no b, o, r, t to teach robot",
        ("bench", "labelling", "--data", str(plus)): "its labels (+) are not those of any installed `labelling` "
                                                     "benchmark (labelling: 0-9; letters-labelling: A-Z, a-z)",
        ("bench", "writing", "--data", str(mixed)): "its labels (7, A) are not those of any installed `writing`",
        ("bench", "labelling", "--data", str(tmp_path / "none.jsonl")): "no such file",
        ("bench", "writing", "--data", str(_file(tmp_path / "bad.jsonl", []).with_suffix(".txt"))): "no such file",
    }
    (tmp_path / "junk.jsonl").write_text("not json\n")
    cases[("bench", "labelling", "--data", str(tmp_path / "junk.jsonl"))] = "is not a file of the shared format"
    for args, what in cases.items():
        assert what in one_line(capsys, *args), args
    # the letters' own command ran, with the options given, and the output says which bench it is
    status, _, err = isac(capsys, "bench", "labelling", "--data", str(caps), "--limit", "0")
    assert status == 2 and err.splitlines() == [
        ("caps.jsonl holds A, C, I, S: running `isac bench letters-labelling` (letters labelled through the "
         "simulated arm)"), "error: --limit must be at least 1, got 0"], err


def test_isac_demo_letters_is_the_letters_skill_s_demo(capsys, monkeypatch):
    from isac_skill_letters.demo import demo_cmd
    from isac_skill_writing import demo

    assert demo.demo_variants()["letters"].load() is demo_cmd
    # the options the letters' demo takes reach it (its own checks answer), the digits' only are refused
    assert "--port wants a TCP port" in one_line(capsys, "demo", "--letters", "--port", "0")
    assert "--pacing is fast or realtime" in one_line(capsys, "demo", "--letters", "--pacing", "slow")
    assert "isac demo --letters takes no --seed" in one_line(capsys, "demo", "--letters", "--seed", "3")
    assert "one demo at a time" in one_line(capsys, "demo", "--letters", "--cursive")
    assert "takes no argument 'x'" in one_line(capsys, "demo", "--letters", "x")
    # without the letters skill installed (no entry point of the group), --letters is said to be missing
    monkeypatch.setattr(demo, "demo_variants", dict)
    assert "no installed skill ships a 'letters' demo (installed: none)" in one_line(capsys, "demo", "--letters")


# -- numbers as people say them (issue 27): the writing skill's, unless "the word" says they are to be spelled ----
def _written(text: str) -> list[tuple[str, list[str]]]:
    """What ``text`` makes the installed skills write: each goal's skill and the labels its ``expand`` gives."""
    from isac_arch.config import load_config
    from isac_arch.language import parse_command
    from isac_arch.skills import Goal, discover_skills, merged_lexicon

    skills = discover_skills()
    lex = merged_lexicon(load_config(environ={}).lexicon, skills)
    return [(g.skill, skills[g.skill]().expand(Goal(g.action, g.object, g.modifiers, g.words)))
            for g in parse_command(text, lex)]


@pytest.mark.parametrize("text, expected", [
    ("write 12", [("writing", ["1", "2"])]),
    ("write twelve", [("writing", ["1", "2"])]),  # was spelled t-w-e-l-v-e ("teach me one (label t)")
    ("write the number twelve", [("writing", ["1", "2"])]),  # was "number" and "twelve", each spelled
    ("write one hundred and five", [("writing", ["1", "0", "5"])]),
    ("write 2026", [("writing", ["2", "0", "2", "6"])]),
    ("write two thousand and twenty six", [("writing", ["2", "0", "2", "6"])]),
    ("write the word twelve", [("letters", list("twelve"))]),
    ("write the word ISAC", [("letters", list("ISAC"))]),
    ("write cat and 7", [("letters", list("cat")), ("writing", ["7"])]),
    ("write four and two", [("writing", ["4"]), ("writing", ["2"])]),
    ("write 1 2 3", [("writing", ["1"]), ("writing", ["2"]), ("writing", ["3"])]),
])
def test_numbers_are_written_as_digits_and_the_word_cue_spells_letters(text, expected):
    assert _written(text) == expected


@pytest.mark.parametrize("text", ["write -3", "write 2.5", "write minus three"])
def test_negative_and_decimal_numbers_are_refused_in_one_line_saying_what_is_written(text):
    from isac_arch.language import CommandError

    with pytest.raises(CommandError) as ei:
        _written(text)
    msg = str(ei.value)
    assert "\n" not in msg and "I write whole numbers from 0 up, in digits or in words" in msg, msg


def test_each_sentence_of_the_issue_through_a_group_names_what_it_would_write(tmp_path):
    """The whole language path (``isac say`` -> the goal agent -> the executive's lookup in LTM), nothing taught:
    each command is answered with the models it lacks, which are the labels it would write, in order; "write -3"
    is refused by the goal agent in one line, before anything is looked up."""
    from isac_arch.testing import running_group

    lacks = {
        "write 12": "'12' yet: teach me one (label 1), one (label 2)",
        "write twelve": "'twelve' yet: teach me one (label 1), one (label 2)",
        "write the number twelve": "'twelve' yet: teach me one (label 1), one (label 2)",
        "write one hundred and five": ("'one hundred and five' yet: teach me one (label 1), one (label 0), "
                                       "one (label 5)"),
        "write the word twelve": ("'twelve' yet: teach me one (label t), one (label w), one (label e), one (label l), "
                                  "one (label v)"),
    }
    with running_group(tmp_path, agents=["ltm", "wms", "goal", "executive"]) as g:
        for text, said in lacks.items():
            r = g.cli("say", text, "--timeout", "60", check=False)
            assert r.returncode == 1 and r.stdout == f"I have no behaviour model for {said}\n", (text, r.stdout,
                                                                                                  r.stderr)
        r = g.cli("say", "write -3", "--timeout", "60", check=False)
        assert r.returncode == 1 and len(r.stdout.splitlines()) == 1 and not r.stderr, (r.stdout, r.stderr)
        assert r.stdout.startswith("I cannot write the signed number -3: I write whole numbers from 0 up"), r.stdout
