#!/usr/bin/env bash
# Set up everything on a fresh Debian 12 / Python 3.11 machine: a virtual
# environment in .venv with the package and its dependencies (torch 2.13.0 CPU
# build), and libllvm19 through apt when Dr.Jit's LLVM backend is unusable
# (Debian 12's default libLLVM-15 aborts Mitsuba's llvm variant).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
VPY=.venv/bin/python
"$VPY" -m pip install -q --upgrade pip
# torch first and pinned: an unpinned torch would pull a multi-GB CUDA build
"$VPY" -m pip install -q "torch==2.13.0"
"$VPY" -m pip install -q -e ".[test]"

# Mitsuba: probe the LLVM variant in a child process; install libllvm19 if it is unusable.
probe() { DATAGEN_CACHE_DIR=$(mktemp -d) "$VPY" -c "from datagen.mitsuba import select_variant; print(select_variant())" 2>/dev/null | tail -n 1; }
variant=$(probe || echo scalar_rgb)
if [ "$variant" != "llvm_ad_rgb" ]; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
        echo "Dr.Jit's LLVM backend is unusable; installing libllvm19" >&2
        (apt-get install -y -q libllvm19 >/dev/null 2>&1 || (apt-get update -q >/dev/null 2>&1 && apt-get install -y -q libllvm19 >/dev/null 2>&1)) \
            || echo "could not install libllvm19: Mitsuba will use scalar_rgb (slower)" >&2
        variant=$(probe || echo scalar_rgb)
    else
        echo "Dr.Jit's LLVM backend is unusable and apt is not available: Mitsuba will use scalar_rgb (slower)." >&2
        echo "Install libLLVM >= 16 (Debian: apt-get install libllvm19) to speed rendering up." >&2
    fi
fi
# HDF5's own command-line tools (h5dump): a test reads a shard with them, without h5py's filters.
if ! command -v h5dump >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
        (apt-get install -y -q hdf5-tools >/dev/null 2>&1 || (apt-get update -q >/dev/null 2>&1 && apt-get install -y -q hdf5-tools >/dev/null 2>&1)) \
            || echo "could not install hdf5-tools: the h5dump test will be skipped" >&2
    else
        echo "h5dump is not installed (Debian: apt-get install hdf5-tools): the h5dump test will be skipped" >&2
    fi
fi
echo "setup done: Mitsuba variant $variant" >&2
