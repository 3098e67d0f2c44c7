"""An agent that falls idle after work gives its process's free heap back (issue 26): glibc's malloc keeps freed
memory mapped until ``malloc_trim``; the agent loop calls it once, :data:`isac_arch.agent.TRIM_AFTER_S` after its
last message."""

from __future__ import annotations

import subprocess
import sys

import pytest

CODE = """
from isac_arch.agent import _trim_heap
def rss():
    return next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmRSS')) / 1024
chunks = [bytearray(50_000) for _ in range(3000)]  # 150 MB from malloc's heap, under its mmap threshold
keep = chunks[-1]  # the heap's top stays in use: free() alone cannot shrink it
del chunks
before = rss(); _trim_heap(); after = rss(); _trim_heap(); again = rss()
print(before, after, again)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim and /proc are Linux's")
def test_the_trim_gives_freed_heap_back():
    r = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    before, after, again = map(float, r.stdout.split())
    assert before - after > 100, (before, after)  # of the 150 MB freed, most is returned
    assert abs(again - after) < 20  # a second trim within a second is not repeated, and there is nothing to give

