#!/usr/bin/env bash
# Set up a fresh machine: offscreen-rendering libraries (Debian), a virtual environment
# in .venv, and the project with its dev extras. Safe to rerun.
set -euo pipefail
cd "$(dirname "$0")/.."

# EGL (Mesa's software rasteriser) for mujoco.Renderer offscreen.
need=()
for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri libgles2; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if [ "${#need[@]}" -gt 0 ]; then
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}"
fi

[ -x .venv/bin/python ] || python3 -m venv .venv
# torch==2.13.0 resolves to the CPU wheel kept in /opt/wheels on this kind of machine.
FIND_LINKS=()
[ -d /opt/wheels ] && FIND_LINKS=(--find-links /opt/wheels)
.venv/bin/python -m pip install -q "${FIND_LINKS[@]}" -e ".[dev]"
