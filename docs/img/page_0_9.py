"""Make docs/img/page-0-9.png: the arm writes 0-9, 30 mm tall, on a page of two lines.

The demo's teaching (the most typical shipped digit of each label, taught through the arm, a misread label
corrected as a teacher would), a clean page, then two spoken commands. Run: ``.venv/bin/python
docs/img/page_0_9.py docs/img/page-0-9.png [realtime|fast]`` (about a minute on 2 cores; the arm's pacing,
default realtime, the group's default).
"""
import tempfile, json, sys
from pathlib import Path
from isac_arch.testing import running_group
from isac_arch.cli.arm import teach

if __name__ == "__main__":
    out_png = sys.argv[1]
    pacing = sys.argv[2] if len(sys.argv) > 2 else "realtime"
    with tempfile.TemporaryDirectory() as d, running_group(Path(d), overrides={"agents.actuator.params.pacing": pacing}) as g:
        from isac_handwriting.teacher import typical
        from isac_handwriting.strokes import load_characters
        from isac_skill_writing.recognition import TemplateRecogniser
        tw = TemplateRecogniser.load().template_writers
        ds = [d for d in load_characters() if d.writer not in tw]
        for i in range(10):
            lab = str(i)
            c = [d for d in ds if d.label == lab and d.quality == "OK"] or [d for d in ds if d.label == lab]
            r = teach(g.bb, lab, {"record": typical(c).to_record()}, teacher="digits")
            if r.get("label") != str(i) and r.get("model"):
                g.cli("memory", "relabel", r["model"], str(i))
            print(i, r.get("label"), flush=True)
        g.request("actuator.query", "observe", {"observer": "page", "op": "clear", "args": {}})
        for cmd in ("write zero one two three four 30 millimetres tall", "write five six seven eight nine 30 millimetres tall"):
            r = g.cli("say", cmd, check=False); print(cmd, r.returncode, r.stdout.strip()[-200:], flush=True)
        r = g.request("actuator.query", "observe", {"observer": "page", "op": "png", "args": {"region_mm": [0, 50, 210, 200]}})
        Path(out_png).write_bytes(r.arrays["png"].to_numpy().tobytes())
