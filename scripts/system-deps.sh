#!/usr/bin/env bash
# Install the system packages isac-arch needs, only those missing: tesseract-ocr (the paper's recogniser),
# libosmesa6 (headless MuJoCo rendering), python3-venv (for `make setup`), espeak-ng and sox (the speech
# agent's tests and benchmark synthesise commands and mix noise), pocketsphinx-testdata (real recordings of
# people, decoded by the speech tests), graphviz (`isac graph --out FILE.png`, and the docs' picture of the group
# that tests/core/test_graph.py draws), tcpdump (tests/e2e/test_hosts.py reads the link between two test hosts),
# chromium (the browser tests/e2e/test_view.py opens `isac view` in).
# Debian/Ubuntu, with apt-get.
set -euo pipefail
missing=()
command -v tesseract >/dev/null 2>&1 || missing+=(tesseract-ocr)
ldconfig -p 2>/dev/null | grep -q libOSMesa || missing+=(libosmesa6)
python3 -c "import ensurepip, venv" >/dev/null 2>&1 || missing+=(python3-venv)
command -v espeak-ng >/dev/null 2>&1 || missing+=(espeak-ng)
command -v sox >/dev/null 2>&1 || missing+=(sox)
[ -f /usr/share/pocketsphinx/test/data/goforward.raw ] || missing+=(pocketsphinx-testdata)
command -v dot >/dev/null 2>&1 || missing+=(graphviz)
command -v chromium >/dev/null 2>&1 || missing+=(chromium)
command -v tcpdump >/dev/null 2>&1 || missing+=(tcpdump)
if [ ${#missing[@]} -eq 0 ]; then
  echo "system packages: all present (tesseract-ocr, libosmesa6, python3-venv, espeak-ng, sox, pocketsphinx-testdata, graphviz, chromium, tcpdump)"
  exit 0
fi
echo "system packages: installing ${missing[*]}"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else
    echo "error: need root (or sudo) to apt-get install ${missing[*]}; install them, then rerun" >&2; exit 1
  fi
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
