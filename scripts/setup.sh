#!/usr/bin/env bash
# One-step set-up on a fresh Linux machine (Python >= 3.10), then run the demo or the tests.
#   bash scripts/setup.sh demo   # install everything, run `sapling-jax demo out=demo_out`
#   bash scripts/setup.sh test   # install everything (with the dev extra), run the test suite
# System libraries open3d needs are installed with apt-get when missing and we are root;
# otherwise the exact apt-get line is printed. A venv is created in .venv unless one is active.
set -euo pipefail
cd "$(dirname "$0")/.."
what="${1:-demo}"

need=()
for lib in libusb-1.0.so.0 libGL.so.1 libEGL.so.1 libgomp.so.1; do
  ldconfig -p 2>/dev/null | grep -q "$lib" || need+=("$lib")
done
if [ ${#need[@]} -gt 0 ]; then
  pkgs="libusb-1.0-0 libgl1 libegl1 libgomp1"
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "setup: installing system libraries for open3d: $pkgs"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $pkgs >/dev/null
  else
    echo "setup: open3d needs ${need[*]}; install them with: sudo apt-get install -y $pkgs" >&2
    exit 1
  fi
fi

# The test suite opens the HTML report in headless Chromium (skipped when it cannot be installed).
if [ "$what" = test ] && ! command -v chromium >/dev/null && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  echo "setup: installing chromium for the report test"
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
    || echo "setup: chromium could not be installed; the report test will be skipped" >&2
fi

if [ -z "${VIRTUAL_ENV:-}" ]; then
  [ -x .venv/bin/python ] || python3 -m venv .venv
  # shellcheck disable=SC1091
  . .venv/bin/activate
fi
python -m pip install -q --upgrade pip
if [ "$what" = test ]; then
  python -m pip install -q -e ".[dev]"
  python -m pytest -n 2 --dist loadfile -q tests
else
  python -m pip install -q -e .
  sapling-jax demo out="${OUT:-demo_out}"
fi
