#!/usr/bin/env bash
# Install what stereoloc-gym needs on a fresh Debian machine with Python >= 3.11:
# the EGL / Mesa system libraries (only where missing), a virtual environment in
# .venv, and the package with its test extras. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."

need=()
have_lib() { ldconfig -p 2>/dev/null | grep -q "$1"; }
have_lib 'libEGL.so.1' || need+=(libegl1)
[ -e /usr/lib/x86_64-linux-gnu/dri/swrast_dri.so ] || ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1 \
  || ls /usr/lib/*/libEGL_mesa.so.0 >/dev/null 2>&1 || need+=(libgl1-mesa-dri libegl-mesa0)
have_lib 'libGL.so.1' || need+=(libgl1)
# pyrender imports its pyglet viewer, whose X11 bindings load libXrender even when headless
have_lib 'libXrender.so.1' || need+=(libxrender1)
# numba's OpenMP threading layer: the fast cost backends' threads start with little latency
have_lib 'libgomp.so.1' || need+=(libgomp1)
python3 -c 'import ensurepip' >/dev/null 2>&1 || need+=(python3-venv)
if [ ${#need[@]} -gt 0 ]; then
  echo "setup: installing system packages: ${need[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip >/dev/null
# the versions CI ran (constraints/ci.txt); scripts/ci_newest.sh tries the newest allowed
.venv/bin/python -m pip install -q -e '.[test]' -c constraints/ci.txt
# the renderer's imports, as the package makes them (EGL): a missing library stops here
versions=$(.venv/bin/python -c 'import stereoloc_gym.render, pyrender, OpenGL; print("pyrender", pyrender.__version__, "PyOpenGL", OpenGL.__version__)')
echo "setup: ready ($(.venv/bin/python --version), $versions)"
