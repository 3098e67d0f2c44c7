"""What ``isac teach c`` says (issue 27): the sample the teacher dragged is named ``sample`` (it is an id of the
shipped letters, not a digit), and the label the skill found reads "labelled c" (not "this is a c", which reads
"this is a a" for an a). The path is the real letter teacher's on the real ISAC body; the lines are those the CLI
prints of the actuator's answer."""

from __future__ import annotations

from isac_skill_letters.teacher import LetterTeacher

from isac_arch.body.physics import BodyPhysics
from isac_arch.cli.arm import taught_lines


def test_the_letter_teacher_names_its_sample_and_the_cli_says_labelled():
    path = LetterTeacher().path(BodyPhysics.of(), "a", {})
    sample = path.meta["sample"]
    assert "digit" not in path.meta and sample.startswith("data/1") and "#" in sample
    out = {"meta": path.meta, "episode": "ep-000001", "n_samples": 150, "result": "model_learned",
           "model": "proc-000001", "label": "a", "confidence": 0.9, "learning_s": 0.1}
    taught, learned = taught_lines("a", out)
    assert taught.startswith(f"taught a (sample {sample}, writer {path.meta['writer']}, size_mm 40.0): "
                             "episode ep-000001 with 150 samples"), taught
    assert learned == "learned behaviour model proc-000001: labelled [bold]a[/] (confidence 0.90, learning 100 ms)"
