#!/bin/bash
# Prepares .gpu/ in the repository root for scripts/gpu-check.sh (run here, on the development
# machine): the ordinary release `ceslam` and the `gpu_rollout` test binary, debug info
# stripped (no special build: the vector kernels are chosen at run time, so this is the binary
# users run), and this machine's Vulkan loader (the device image has none). About 25 MB to carry
# (the run tool carries 64 MiB). The binaries need the glibc of this machine or newer.
set -eu
cd "$(dirname "$0")/.."
rm -rf .gpu; mkdir -p .gpu/lib
cargo build --release
objcopy --strip-debug target/release/ceslam .gpu/ceslam
bin=$(cargo test --release --test gpu_rollout --no-run --message-format=json \
  | python3 -c "import json, sys; print([j['executable'] for j in map(json.loads, sys.stdin) if j.get('executable') and 'gpu_rollout' in j['executable']][0])")
objcopy --strip-debug "$bin" .gpu/gpu_rollout
loader=$(ldconfig -p | awk '/libvulkan\.so\.1 .*x86-64/{print $NF; exit}')
[ -n "$loader" ] || { echo "no libvulkan.so.1 here: apt-get install libvulkan1"; exit 2; }
cp -L "$loader" .gpu/lib/libvulkan.so.1
echo "$(git rev-parse --short HEAD 2>/dev/null || echo no-git)$(git diff --quiet 2>/dev/null || echo +dirty) $(date -u +%F)" > .gpu/BUILD
du -sh .gpu
