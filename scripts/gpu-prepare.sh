#!/bin/bash
# Prepares .gpu/ and .gl/ in the repository root for scripts/gpu-check.sh (run here, on the
# developer machine): a portable (x86-64-v3) stripped release binary and gpu_rollout test
# binary, and the Vulkan loader packages (the device machine has neither a Rust toolchain nor
# a Vulkan loader). Then, on the GPU machine, with .gpu and .gl carried beside the checkout:
#   bash scripts/gpu-check.sh        (about 5 minutes; give it a limit of ~400 s)
set -eu
grep -qx '/.gpu/' .git/info/exclude || echo /.gpu/ >> .git/info/exclude
grep -qx '/.gl/' .git/info/exclude || echo /.gl/ >> .git/info/exclude
mkdir -p .gpu .gl
export RUSTFLAGS="-C target-cpu=x86-64-v3"   # AVX2 + FMA for the scalar mul_add too (the kernels choose at run time)
cargo build --release --target-dir target/portable
objcopy --strip-debug target/portable/release/ceslam .gpu/ceslam
bin=$(cargo test --release --target-dir target/portable --test gpu_rollout --no-run --message-format=json \
      | python3 -c "import json,sys; print([j['executable'] for j in map(json.loads, sys.stdin) if j.get('executable') and 'gpu_rollout' in j['executable']][0])")
objcopy --strip-debug "$bin" .gpu/gpu_rollout
mkdir -p /tmp/amd64/partial
o='-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/amd64'
apt-get $o update -qq
(cd .gl && apt-get $o download libvulkan1)
du -sh .gpu .gl
