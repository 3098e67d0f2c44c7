"""Shared fixtures: real groups on free ports, headless rendering."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
# timeouts are guards against what never happens: on a loaded machine wait longer instead of failing
os.environ.setdefault("ISAC_TEST_PATIENCE", "3")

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
