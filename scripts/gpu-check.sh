#!/bin/bash
# The device check of the GPU evaluator on an NVIDIA GPU (H100 or H200), in about 5 minutes.
# Needs .gpu/ and .gl/ from scripts/gpu-prepare.sh beside the checkout. Everything printed is
# also written to $OUT/check.log, the bench rows to $OUT/*.json. What it prints goes, with the
# card and date, into docs/PERFORMANCE.md ("Hardware GPU").
set -u
R=$(cd "$(dirname "$0")/.." && pwd)
D=$R/.gpu
O=${OUT:-/tmp/out}; mkdir -p "$O"
exec > >(tee "$O/check.log") 2>&1
t0=$(date +%s)
step() { echo; echo "=== [$(( $(date +%s) - t0 )) s] $*"; }

step "loader and card"
for f in "$R"/.gl/*.deb; do [ -f "$f" ] && dpkg -x "$f" /; done; ldconfig
if [ -z "$(ls /usr/share/vulkan/icd.d/nvidia* /etc/vulkan/icd.d/nvidia* 2>/dev/null)" ] \
   && [ -f /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json ]; then
  export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
fi
nvidia-smi --query-gpu=name,driver_version,clocks.sm,clocks.max.sm,power.limit --format=csv

step "adapters"
timeout 60 "$D/ceslam" adapters

step "shader report (device-free estimate, for comparison with the timings below)"
"$D/ceslam" bench --shader-report --landmarks 30,100 | grep -E "kernel|trusted"

step "GPU tests on hardware (CESLAM_REQUIRE_GPU=1)"
CESLAM_REQUIRE_GPU=1 timeout 150 "$D/gpu_rollout" --test-threads=1 --nocapture 2>&1 \
  | grep -E "adapter|worst|flips|agree|kernel|test result|panicked|FAILED|ok$" | head -80

step "ceslam bench, GPU: TCM and TUO, expected and sampled, 1,024-65,536 candidates, 30 and 100 landmarks"
for k in tiles workgroup; do
  timeout 60 "$D/ceslam" bench --backend gpu --tcm-kernel $k --cost tcm --candidates 1024,4096,16384,65536 --landmarks 30 --min-time-ms 1000 --json > "$O/gpu_tcm_$k.json"
done
timeout 40 "$D/ceslam" bench --backend gpu --cost tcm --candidates 1024,4096 --landmarks 100 --min-time-ms 1000 --json > "$O/gpu_tcm_100.json"
timeout 40 "$D/ceslam" bench --backend gpu --cost tcm --rollout sampled --samples 4 --candidates 1024,4096 --landmarks 30 --min-time-ms 1000 --json > "$O/gpu_tcm_sampled.json"
timeout 40 "$D/ceslam" bench --backend gpu --cost tuo --rollout expected,sampled --candidates 1024,16384,65536 --landmarks 30,100 --min-time-ms 500 --json > "$O/gpu_tuo.json"

step "ceslam bench, CPU path on this host (all cores, f64)"
timeout 40 "$D/ceslam" bench --backend cpu --cost tcm,tuo --candidates 1024 --landmarks 30 --min-time-ms 1000 --json > "$O/cpu.json"
python3 - "$O" <<'PY'
import json, sys, glob
for f in sorted(glob.glob(sys.argv[1] + "/*.json")):
    try:
        rows = json.load(open(f))
    except Exception as e:
        print(f, "unreadable:", e); continue
    for r in rows:
        frac = r.get("fraction_of_peak")
        print(f"{f.split('/')[-1]:22s} {r['cost']} {r['rollout']:8s} L={r['landmarks']:3d} {r['candidates']:6d}: "
              f"{r['rollouts_per_s']:12.1f} rollouts/s {r['gflops']:9.1f} GFLOP/s of peak "
              f"{'-' if frac is None else f'{100*frac:.1f}%'} CE iter/eval {r.get('ce_iteration_over_evaluation', float('nan')):.3f}")
PY

step "one paper optimisation orbit: run --orbits 2 minus --orbits 1 (TCM, 4,096 candidates, 10 iterations)"
for orbits in 1 2; do
  s=$(date +%s.%N)
  timeout 100 "$D/ceslam" run --quiet --backend gpu --cost tcm --candidates 4096 --ce-iterations 10 --orbits $orbits --out "$O/orbit$orbits" >/dev/null
  e=$(date +%s.%N)
  echo "orbits=$orbits: $(python3 -c "print(f'{$e-$s:.2f}')") s wall"
done
rm -rf "$O/orbit1" "$O/orbit2"
step "done"
