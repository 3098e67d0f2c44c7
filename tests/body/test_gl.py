"""MuJoCo's OpenGL is loaded by the first picture, not by MuJoCo's import (issue 26): an agent's process hides
it (:func:`isac_arch.body.gl.hide_gl`, as the supervisor's process entry does), and the renderer loads it when
asked for a picture, which is then a real one. In a fresh interpreter: this one has imported MuJoCo already."""

from __future__ import annotations

import json
import subprocess
import sys

_CODE = """
import json, os
from isac_arch.body.gl import hide_gl
hide_gl()
from isac_arch.body import load_body
from isac_arch.body.physics import BodyPhysics
from isac_arch.body.render import render_frame

def gl_mapped():
    return any(n in open('/proc/self/maps').read() for n in ('libOSMesa', 'libLLVM', 'libEGL'))

ph = BodyPhysics(load_body())
for _ in range(10):
    ph.step()
before = gl_mapped()
img = render_frame(ph, camera='page', width=160, height=120)
print(json.dumps({'before': before, 'after': gl_mapped(), 'env': os.environ['MUJOCO_GL'],
                  'shape': list(img.shape), 'levels': int(len({int(v) for v in img.reshape(-1)[::7]}))}))
"""


def test_the_first_picture_loads_opengl_and_is_a_real_picture():
    r = subprocess.run([sys.executable, "-c", _CODE], capture_output=True, text=True, timeout=300,
                       env={**__import__("os").environ, "MUJOCO_GL": "osmesa"})
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["before"] is False, "MuJoCo's import loaded OpenGL though it was hidden"
    assert out["after"] is True and out["env"] == "osmesa"
    assert out["shape"] == [120, 160, 3]
    assert out["levels"] > 20, "the picture is flat: nothing was drawn"
