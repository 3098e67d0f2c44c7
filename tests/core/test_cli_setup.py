"""Issue 27: ``make setup`` on a fresh clone printed 164 lines of setuptools warnings, three per package, from
``license = { text = ... }`` in the pyproject.toml files (a TOML table, deprecated since setuptools 77: it wants
an SPDX expression string, and ``license-files``). Every pyproject.toml of the repository is checked here, as
setuptools reads it."""

from __future__ import annotations

import re
import subprocess
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _pyprojects() -> list[Path]:
    out = subprocess.run(["git", "ls-files", "*pyproject.toml"], cwd=REPO, capture_output=True, text=True)
    files = [REPO / f for f in out.stdout.split()] if out.returncode == 0 else list(REPO.rglob("pyproject.toml"))
    return [f for f in files if ".venv" not in f.parts]


def test_every_package_declares_its_licence_as_setuptools_wants():
    files = _pyprojects()
    assert len(files) >= 8, files
    for f in files:
        data = tomllib.loads(f.read_text())
        project, build = data["project"], data["build-system"]
        lic = project.get("license")
        assert lic is None or isinstance(lic, str), f"{f}: license must be an SPDX string, not a table ({lic!r})"
        for pattern in project.get("license-files", []):
            assert list(f.parent.glob(pattern)), f"{f}: license-files {pattern!r} names no file"
        assert not any(c.startswith("License ::") for c in project.get("classifiers", [])), \
            f"{f}: a licence classifier beside the SPDX licence is deprecated"
        st = [r for r in build["requires"] if r.startswith("setuptools")]
        assert st and re.fullmatch(r"setuptools>=(\d+).*", st[0]) and int(re.match(r"setuptools>=(\d+)", st[0])[1]) \
            >= 77, f"{f}: an SPDX licence string needs setuptools>=77, it asks {st}"
