#!/usr/bin/env bash
# goatlab set-up and entry point for a fresh machine (no venv, no torch needed beforehand).
#   bash run.sh demo   install everything, then measure the shipped goat and draw it (out/demo/)
#   bash run.sh test   install everything, then run the test suite
# Anything after the first word is passed on (to `goatlab demo` or to pytest).
set -euo pipefail
cd "$(dirname "$0")"
what="${1:-demo}"
shift || true

venv=.venv
stamp="$venv/.goatlab-installed"
want="$(sha256sum pyproject.toml | cut -d' ' -f1)"
if [ ! -x "$venv/bin/python" ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  # open3d needs Debian's libusb-1.0-0 (the Azure Kinect SDK's USB layer).
  if ! ldconfig -p 2>/dev/null | grep -q "libusb-1.0.so.0"; then
    if [ "$(id -u)" = 0 ]; then
      (apt-get update -qq && apt-get install -y -qq libusb-1.0-0) >/dev/null
    else
      echo "run.sh: please install Debian's libusb-1.0-0 (needed by open3d): sudo apt-get install libusb-1.0-0" >&2
    fi
  fi
  # The GUI tests drive Debian's chromium headless (playwright, executable_path=/usr/bin/chromium).
  if [ ! -x /usr/bin/chromium ] && [ "$(id -u)" = 0 ]; then
    (apt-get update -qq && apt-get install -y -qq chromium) >/dev/null || echo "run.sh: could not install chromium; the GUI tests will be skipped" >&2
  fi
  python3 -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet --upgrade pip
  # torch is pinned in pyproject.toml (2.13.0, the CPU build); an unpinned torch pulls GBs of CUDA.
  "$venv/bin/python" -m pip install --quiet -e ".[dev]"
  echo "$want" > "$stamp"
fi

case "$what" in
  demo) exec "$venv/bin/goatlab" demo "$@" ;;
  test) exec "$venv/bin/python" -m pytest -q "$@" ;;
  *) echo "usage: bash run.sh [demo|test] [args...]" >&2; exit 2 ;;
esac
