#!/bin/bash
# The device check of the GPU evaluator on a lent NVIDIA machine (H100 or H200).
#
# Needs .gpu/ from scripts/gpu-prepare.sh (run on the development machine; nothing is built
# here: the device machine has no Rust toolchain, and the kernels are chosen at run time, so
# the ordinary release binary is the one measured). Carry it: run tool `carry: [".gpu"]`,
# command `bash scripts/gpu-check.sh`, timeout_s about DEADLINE + 60.
#
# What comes back in $OUT (5 files, the run tool returns at most 8):
#   check.log         everything printed
#   env.txt           date, host CPU, card, driver, loader
#   shader_report.json  the device-free estimate, for comparison with the timings
#   equivalence.log   tests/gpu_rollout.rs on the card (CESLAM_REQUIRE_GPU=1)
#   rows.jsonl        one line per bench row, appended as each row finishes (or is skipped)
# Scratch (pipeline cache, per-row stderr) goes to /tmp/ceslam-check.
#
# Time plan: DEADLINE seconds from the start (default 420). Each bench row runs in its own
# process, so a row cut by its limit loses only itself (SIGTERM stops ceslam at its next safe
# point, after the GPU batch in flight; `timeout -k 5` kills it 5 s later if that is too late); before a row starts, its time is
# predicted from the last row of the same kind (wall time scaled by the work) and the row is
# skipped, with a line in rows.jsonl, when it would end past DEADLINE - RESERVE (the CPU rows).
# With no NVIDIA adapter the GPU steps stop at once (SMOKE=1: run them on whatever adapter
# there is, at tiny sizes: the test of this script on lavapipe).
set -u
R=$(cd "$(dirname "$0")/.." && pwd)
D=${D:-$R/.gpu}
O=${OUT:-/tmp/out}
S=/tmp/ceslam-check
SMOKE=${SMOKE:-0}
DEADLINE=${DEADLINE:-420}
RESERVE=${RESERVE:-40}
mkdir -p "$O"; rm -rf "$S"; mkdir -p "$S"
exec > >(tee "$O/check.log") 2>&1
t0=$(date +%s)
now() { echo $(( $(date +%s) - t0 )); }
step() { echo; echo "=== [$(now) s] $*"; }
export CESLAM_PIPELINE_CACHE=$S/cache XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-$S}
mkdir -p "$CESLAM_PIPELINE_CACHE"
if [ ! -x "$D/ceslam" ]; then
  echo "no $D/ceslam: run scripts/gpu-prepare.sh on the development machine and carry .gpu"
  exit 2
fi

step "environment"
{
  echo "date: $(date -u +%FT%TZ)"
  echo "build: $(cat "$D/BUILD" 2>/dev/null || echo unknown)"
  echo "host: $(uname -srm); $(ldd --version 2>&1 | head -1)"
  echo "cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2-) x $(nproc)"
  nvidia-smi --query-gpu=name,driver_version,clocks.sm,clocks.max.sm,power.limit,memory.total \
    --format=csv,noheader 2>&1 | head -2 | sed 's/^/card: /'
} > "$O/env.txt"
# The image has no Vulkan loader: the carried one, unless the system has its own.
if ! ldconfig -p 2>/dev/null | grep -q 'libvulkan\.so\.1 '; then
  export LD_LIBRARY_PATH=$D/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}
  echo "loader: carried ($D/lib)" >> "$O/env.txt"
fi
# NVIDIA's Vulkan driver manifest: the standard folders, the GKE-style one, or one written
# for libGLX_nvidia.so.0 when only the library is there.
icd=$(ls /etc/vulkan/icd.d/nvidia*.json /usr/share/vulkan/icd.d/nvidia*.json \
         /usr/local/nvidia/share/vulkan/icd.d/nvidia*.json 2>/dev/null | head -1)
if [ -z "$icd" ]; then
  lib=$(ls /usr/lib/x86_64-linux-gnu/libGLX_nvidia.so.0 /usr/local/nvidia/lib64/libGLX_nvidia.so.0 2>/dev/null | head -1)
  if [ -n "$lib" ]; then
    icd=$S/nvidia_icd.json
    printf '{"file_format_version":"1.0.0","ICD":{"library_path":"%s","api_version":"1.3.0"}}\n' "$lib" > "$icd"
  fi
fi
[ -n "$icd" ] && export VK_DRIVER_FILES=$icd VK_ICD_FILENAMES=$icd
echo "vulkan manifest: ${icd:-none}" >> "$O/env.txt"
cat "$O/env.txt"

step "adapters"
timeout -k 5 60 "$D/ceslam" adapters > "$S/adapters.txt" 2>&1
cat "$S/adapters.txt"
if grep -qi nvidia "$S/adapters.txt"; then
  GPU=1; export WGPU_BACKEND=vulkan WGPU_ADAPTER_NAME=NVIDIA
elif [ "$SMOKE" = 1 ]; then
  GPU=1; echo "no NVIDIA adapter: SMOKE run on the adapter there is"
else
  GPU=0; echo "no NVIDIA adapter: the GPU steps are skipped (see the manifest line above)"
fi

step "shader report (no device needed)"
timeout -k 5 60 "$D/ceslam" bench --shader-report --landmarks 30,60,100,200 --json > "$O/shader_report.json" 2> "$S/report.err"
echo "rc=$?"; head -3 "$S/report.err"

if [ "$GPU" = 1 ]; then
  step "equivalence on the card: tests/gpu_rollout.rs"
  tests="expected_costs_match_cpu sampled_costs_match_cpu tcm_variants_agree_bit_for_bit large_maps_run_on_the_device_memory_kernel"
  [ "$SMOKE" = 1 ] && tests="adapters_are_listed_with_their_limits"
  limit=$(( DEADLINE / 3 ))
  CESLAM_REQUIRE_GPU=$([ "$SMOKE" = 1 ] && echo 0 || echo 1) timeout -k 5 $limit \
    "$D/gpu_rollout" --exact $tests --test-threads=1 --nocapture > "$O/equivalence.log" 2>&1
  echo "rc=$? (limit $limit s)"
  grep -E "^test |test result|worst|flip|agree|panicked" "$O/equivalence.log" | head -40
fi

# The last row of each kind: "wall_s work" (work = candidates x samples); the last row of
# each backend, cost and mode: "wall_s work landmarks".
declare -A LAST NEAR
row() { # backend cost mode landmarks candidates [kernel]
  local b=$1 c=$2 m=$3 l=$4 n=$5 k=${6:-}
  local name="$b $c $m L$l n$n${k:+ $k}" kind="$b$c$m$l$k" work=$n
  [ "$m" = sampled ] && work=$(( n * 4 ))
  # The prediction: the last row of this kind scaled by the work; else the last row of the
  # same backend, cost and mode at another map, scaled also by the map (TCM's update grows
  # as n², TUO's visibility test as n); else 30 s.
  local need=30 last=${LAST[$kind]:-} near=${NEAR[$b$c$m]:-}
  if [ -n "$last" ]; then
    need=$(python3 -c "w,n=map(float,'$last'.split()); print(int(w*max(1.0,$work/n))+5)")
  elif [ -n "$near" ]; then
    need=$(python3 -c "w,n,l=map(float,'$near'.split()); p=2 if '$c'=='tcm' else 1; print(int(w*max(1.0,$work/n)*($l/l)**p)+5)")
  fi
  local left=$(( DEADLINE - RESERVE - $(now) ))
  [ "$b" = cpu ] && left=$(( DEADLINE - $(now) ))
  if [ "$need" -ge "$left" ]; then
    echo "skip  $name: predicted $need s, $left s left"
    echo "{\"skipped\": \"$name\", \"predicted_s\": $need, \"left_s\": $left}" >> "$O/rows.jsonl"
    return
  fi
  local s=$(date +%s.%N)
  timeout -k 5 $left "$D/ceslam" bench --json --backend $b ${k:+--tcm-kernel $k} --cost $c --rollout $m \
    --samples 4 --landmarks $l --candidates $n --min-time-ms $MT > "$S/row.json" 2> "$S/row.err"
  local rc=$? wall
  wall=$(python3 -c "print(round($(date +%s.%N) - $s, 2))")
  LAST[$kind]="$wall $work"; NEAR[$b$c$m]="$wall $work $l"
  python3 - "$S/row.json" "$name" "$rc" "$wall" >> "$O/rows.jsonl" <<'PY'
import json, sys
f, name, rc, wall = sys.argv[1:]
try:
    rows = json.load(open(f))
except Exception:
    rows = [{"row": name, "error": "no JSON"}]
for r in rows:
    r.update(row=name, rc=int(rc), wall_s=float(wall))
    print(json.dumps(r))
PY
  printf '%-36s rc=%d %7.1f s  %s\n' "$name" $rc "$wall" \
    "$(python3 -c "import json; r=json.load(open('$S/row.json'))[0]; f=r.get('fraction_of_peak'); print(f\"{r['rollouts_per_s']:.4g} rollouts/s\", '' if f is None else f'{100*f:.1f}% of peak')" 2>/dev/null || tail -1 "$S/row.err")"
}

# Maps: L1 the paper's, L2 the first past the register tiles, L3 the large one (SMOKE: small
# enough for a software adapter).
if [ "$SMOKE" = 1 ]; then N1=2; N2=4; N3=8; T1=64; T3=256; MT=100; L1=10; L2=61; L3=61; L4=61
else N1=4096; N2=16384; N3=65536; T1=4096; T3=65536; MT=500; L1=30; L2=61; L3=100; L4=200; fi
if [ "$GPU" = 1 ]; then
  step "bench on the card, one row per process, in order of importance"
  for n in $N1 $N2; do row gpu tcm expected $L1 $n; done
  for n in $N1 $N2; do row gpu tcm expected $L3 $n; done
  row gpu tcm expected $L2 $N1
  for n in $N1 $N2; do row gpu tcm sampled $L1 $n; done
  for n in $T1 $T3; do row gpu tuo expected $L1 $n; row gpu tuo sampled $L1 $n; done
  for k in tiles workgroup global; do row gpu tcm expected $L1 $N2 $k; done
  row gpu tcm expected $L3 $N1 global
  row gpu tcm expected $L4 $N1
  row gpu tcm expected $L1 $N3
  row gpu tcm sampled $L3 $N1
fi
step "bench, CPU path of this host (f64, all cores), for the ratio"
if [ "$SMOKE" = 1 ]; then row cpu tcm expected $L1 16; else row cpu tcm expected 30 1024; row cpu tuo expected 30 16384; fi

step "done: $(grep -c '"rollouts_per_s"' "$O/rows.jsonl" 2>/dev/null || echo 0) rows, $(grep -c '"skipped"' "$O/rows.jsonl" 2>/dev/null || echo 0) skipped; files in \$OUT: $(ls "$O" | wc -l)"
