"""An agent's loop asks the OS for the priority its config names (``[agents.<name>] priority``), as ros2_control's
controller_manager does for its control loop: SCHED_FIFO, else a nice value; refused, one log line, and it runs on."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest
from pydantic import ValidationError

from isac_arch.agent import _ask_priority
from isac_arch.config import AgentConfig, PriorityConfig


def _in_thread(want: PriorityConfig) -> tuple[str | None, int, int]:
    """What ``_ask_priority`` got on a thread of its own, and that thread's nice value and policy after it."""
    out: list = []

    def run() -> None:
        got = _ask_priority("t", want)
        out.extend([got, os.getpriority(os.PRIO_PROCESS, threading.get_native_id()), os.sched_getscheduler(0)])

    t = threading.Thread(target=run)
    t.start()
    t.join()
    return out[0], out[1], out[2]


def test_a_nice_value_is_taken_by_the_loop_thread_alone():
    before = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    got, nice, policy = _in_thread(PriorityConfig(nice=before + 3))  # a higher nice value: always permitted
    assert got == f"nice {before + 3}" and nice == before + 3 and policy == os.SCHED_OTHER
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == before  # this thread kept its own


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root or CAP_SYS_NICE: not root here")
def test_sched_fifo_is_taken_where_permitted():
    got, _, policy = _in_thread(PriorityConfig(fifo=5, nice=-5))
    assert got == "fifo 5" and policy == os.SCHED_FIFO


_REFUSED = """
import logging, os, sys
from isac_arch.agent import _ask_priority
from isac_arch.config import PriorityConfig
if os.geteuid() == 0:
    os.setgid(65534); os.setuid(65534)  # nobody: no CAP_SYS_NICE, RLIMIT_RTPRIO 0
logging.basicConfig(stream=sys.stderr, level=logging.INFO, format="%(levelname)s %(message)s")
print(_ask_priority("actuator", PriorityConfig(fifo=10)), _ask_priority("routine", PriorityConfig(fifo=10, nice=3)))
"""


def test_a_refusal_is_one_log_line_and_the_loop_runs_on():
    r = subprocess.run([sys.executable, "-c", _REFUSED], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["None", "nice", "3"]  # nothing got, then the nice value asked beside the refusal
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith(("WARNING", "INFO"))]
    assert len(lines) == 2, r.stderr
    assert lines[0].startswith("WARNING actuator: the OS refused SCHED_FIFO 10") and "CAP_SYS_NICE" in lines[0]
    assert lines[1].startswith("WARNING routine: its loop runs at nice 3 (refused: SCHED_FIFO 10")


def test_the_setting_is_checked_with_the_config():
    assert AgentConfig(module="m:A", priority={"fifo": 10}).priority == PriorityConfig(fifo=10)
    assert AgentConfig(module="m:A").priority is None
    for bad in ({"fifo": 100}, {"nice": -21}, {"fifo": 0}, {"realtime": True}):
        with pytest.raises(ValidationError):
            AgentConfig(module="m:A", priority=bad)
