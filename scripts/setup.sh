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
# torch: pyproject.toml asks for a range, whose newest release on an index is a multi-GB CUDA
# build. Where a CPU wheel lies on disk (/opt/wheels on this kind of machine) and the venv has
# no torch yet, install that exact wheel first (its local version, e.g. 2.13.0+cpu, is on no
# index); the project's install then keeps it. A torch already in the venv is left alone.
WHEELS=/opt/wheels
FIND_LINKS=()
if [ -d "$WHEELS" ]; then
    FIND_LINKS=(--find-links "$WHEELS")
    tag=$(.venv/bin/python -c 'import sys; print(f"cp{sys.version_info[0]}{sys.version_info[1]}")')
    wheel=$(find "$WHEELS" -maxdepth 1 -name "torch-*-$tag-*.whl" -printf '%f\n' | sort -V | tail -n 1)
    if [ -n "$wheel" ] && ! .venv/bin/python -c "import torch" >/dev/null 2>&1; then
        version=$(echo "$wheel" | cut -d- -f2)
        .venv/bin/python -m pip install -q "${FIND_LINKS[@]}" "torch==$version"
    fi
fi
.venv/bin/python -m pip install -q "${FIND_LINKS[@]}" -e ".[dev]"
