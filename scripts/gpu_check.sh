#!/usr/bin/env bash
# The GPU path, on a machine with an NVIDIA GPU (never part of CI):
# ONNX Runtime's GPU build (onnxruntime-gpu 1.31.1 from PyPI: CUDA 13,
# cuDNN 9, TensorRT 10), the golden-output test on the CUDA and the
# TensorRT providers, and `gpu_check` (outputs against the CPU provider's
# within 1e-3, inference and whole-frame timings per provider at 320x240
# and 640x480, same run). Prints the table for the README.
#
#   scripts/gpu_check.sh [gpu_check args, e.g. --runs 100]
#
# Offline machines: run `cargo xtask setup --gpu` where PyPI is reachable
# and bring target/onnxruntime-gpu along, with the release build
# (target/release/examples/gpu_check, target/release/deps/model-*). The
# CUDA libraries come from the machine (LD_LIBRARY_PATH), or from the
# PyPI wheels nvidia-cublas, nvidia-cuda-runtime, nvidia-cudnn-cu13 and
# tensorrt-cu13 when they are installed in the Python on PATH.
set -euo pipefail
cd "$(dirname "$0")/.."
lib=target/onnxruntime-gpu/libonnxruntime.so.1.31.1
[ -f "$lib" ] || cargo xtask setup --gpu
export ORT_DYLIB_PATH=$PWD/$lib
# CUDA libraries installed from PyPI wheels live under site-packages/nvidia and tensorrt_libs.
extra=$(python3 - <<'PY' 2>/dev/null || true
import glob, site, os
roots = site.getsitepackages() + [site.getusersitepackages()]
dirs = [d for r in roots for d in glob.glob(os.path.join(r, "nvidia", "*", "lib")) + glob.glob(os.path.join(r, "tensorrt_libs"))]
print(":".join(dirs))
PY
)
[ -n "$extra" ] && export LD_LIBRARY_PATH="$extra${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
if command -v nvidia-smi >/dev/null; then nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader; else echo "nvidia-smi: not found (no NVIDIA driver here)"; fi
status=0
for provider in cuda tensor_rt; do
    echo "== golden-output test on $provider"
    PLANTNAV_ORT_PROVIDER=$provider cargo test --release -p plantnav-ort --test model rust_matches_python \
        || status=1
done
echo "== gpu_check"
cargo run --release -p plantnav-ort --example gpu_check -- "$@" || status=1
exit $status
