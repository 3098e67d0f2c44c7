"""Issue 27: ``make setup`` on a fresh clone printed 164 lines of setuptools warnings, three per package, from
``license = { text = ... }`` in the pyproject.toml files (a TOML table, deprecated since setuptools 77: it wants
an SPDX expression string, and ``license-files``). Every pyproject.toml of the repository is checked here, as
setuptools reads it.

Then 80 more, ten per package: "Editable installation. Please be careful with folders in your working directory
with the same name as your package". setuptools' ``editable_wheel`` (lenient mode, the default) puts a project
on ``sys.path`` with a plain ``.pth`` only when its ``package_dir`` is ``{"": DIR}`` and every package sits under
DIR as its name says; otherwise (a flat layout that declares no package-dir, as every project here did) it
installs a meta path finder, which Python consults after every ``sys.path`` entry, so a same-named folder in the
working directory outranks it, and it warns so. (Strict mode warns too, of its auxiliary folder; compat mode is
deprecated.) Each project's folder holds its packages and nothing else importable, so each declares
``package-dir = {"" = "."}``: its folder goes on ``sys.path`` and the package is found as a regular install's
would be."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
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


def _packages(data: dict, root: Path) -> list[str]:
    """The top-level packages a pyproject.toml installs: listed (``packages``) or found (``packages.find``)."""
    st = data["tool"]["setuptools"]
    if isinstance(st.get("packages"), list):
        return sorted({p.split(".")[0] for p in st["packages"]})
    include = st["packages"]["find"]["include"]
    return sorted(d.name for d in root.iterdir() if d.is_dir() and d.name.isidentifier()
                  and any(re.fullmatch(i.replace("*", ".*"), d.name) for i in include))


def test_every_package_is_installed_editable_by_a_plain_path_entry():
    for f in _pyprojects():
        data, root = tomllib.loads(f.read_text()), f.parent
        assert data["tool"]["setuptools"].get("package-dir") == {"": "."}, \
            f'{f}: [tool.setuptools] package-dir = {{"" = "."}} (else the editable install is a meta path finder)'
        packages = _packages(data, root)
        assert packages and all((root / p / "__init__.py").is_file() for p in packages), (f, packages)
        # the whole folder goes on sys.path: no other folder of it may be a package that something would import
        others = [d.name for d in root.iterdir() if (d / "__init__.py").is_file() and d.name not in packages]
        assert not others, f"{f}: {others} would be importable from every program of the venv"


def test_an_editable_install_prints_no_setuptools_warning(tmp_path: Path):
    # a copy of the smallest skill, installed in a prefix of its own: the venv and the tree are not touched
    # (--ignore-installed: without it pip uninstalls the venv's own isac-skill-gesture first, the prefix
    # notwithstanding, and every later test of the venv runs without the gesture skill)
    src = tmp_path / "gesture"
    shutil.copytree(REPO / "skills" / "gesture", src, ignore=shutil.ignore_patterns("*.egg-info", "__pycache__"))
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--ignore-installed",
                        "--prefix", str(tmp_path / "prefix"), "-e", str(src)], capture_output=True, text=True,
                       timeout=300)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    # pip's own notices are "WARNING:"; setuptools' warnings are classes (BuildBackendWarning, ...) in a !! banner
    assert "Warning" not in out and "!!" not in out, out
    assert list((tmp_path / "prefix").rglob("__editable__.isac_skill_gesture-*.pth"))
    shown = subprocess.run([sys.executable, "-m", "pip", "show", "-f", "isac-skill-gesture"], capture_output=True,
                           text=True, timeout=60)
    assert shown.returncode == 0 and str(tmp_path) not in shown.stdout, "the venv's gesture skill was replaced"
