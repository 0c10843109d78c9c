#!/usr/bin/env bash
# Install the project (editable) with its extras into the venv of PYTHON, quietly and fast:
#   tools/install.sh .venv/bin/python '.[test]' [HOST_PYTHON]
# uv installs the ~70 wheels in parallel: about 10 s against 45-65 s for pip on the 2-core
# box (fresh venv, warm pip cache). Both compile the packages to bytecode here, once: where
# PYTHONDONTWRITEBYTECODE is set (this box's shell sets it) no process could cache it,
# and every daemon start compiled numpy, scipy and zenoh's Python from source again (a
# slave's start took 1.2 s of CPU instead of 0.65). If uv cannot be had (no index, an
# unsupported platform), pip does the same job, only slower.
#
# The Makefile makes the venv without pip (0.2 s instead of 4.4 s for ensurepip): uv comes
# from HOST_PYTHON's pip when the host has one, else from the venv's own pip, bootstrapped.
set -euo pipefail
python=$1
spec=${2:-.}
host=${3:-python3}
quiet=(--quiet --disable-pip-version-check)

venv_pip() {
  "$python" -m pip --version >/dev/null 2>&1 || "$python" -m ensurepip >/dev/null
}

get_uv() {
  "$host" -m pip --python "$python" install "${quiet[@]}" uv >/dev/null 2>&1 && return 0
  venv_pip && "$python" -m pip install "${quiet[@]}" uv >/dev/null 2>&1
}

if get_uv && "$python" -m uv pip install --quiet --compile-bytecode --python "$python" -e "$spec"; then
  exit 0
fi
echo "install: uv unavailable or failed; installing with pip" >&2
venv_pip
"$python" -m pip install "${quiet[@]}" -e "$spec"
