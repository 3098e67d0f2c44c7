"""Shared fixtures: real groups on free ports, headless rendering."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
# timeouts are guards against what never happens: on a loaded machine wait longer instead of failing
os.environ.setdefault("ISAC_TEST_PATIENCE", "3")
# the registry of running groups is this test process's own: the suite runs on two workers (pytest-xdist), and
# a group the user has running on this machine is none of the tests' business
if "ISAC_RUN_DIR" not in os.environ:
    os.environ["ISAC_RUN_DIR"] = tempfile.mkdtemp(prefix="isac-test-run-")
    atexit.register(shutil.rmtree, os.environ["ISAC_RUN_DIR"], ignore_errors=True)

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

from isac_arch.testing import running_group  # noqa: E402


@pytest.fixture
def group(tmp_path: Path):
    """A whole group, as configured by default (but the agents of ``OPTIONAL_IN_TESTS``: speech), on a free port
    with its data in tmp_path."""
    with running_group(tmp_path) as g:
        yield g


@pytest.fixture
def group_factory(tmp_path: Path):
    """``with group_factory(agents=[...], overrides={...}) as g:`` for a subset of agents."""
    counter = {"n": 0}

    def make(**kw):
        counter["n"] += 1
        d = tmp_path / f"g{counter['n']}"
        d.mkdir()
        return running_group(d, **kw)

    return make
