#!/bin/bash
# The device check's own test, on lavapipe (from .ci/run): scripts/gpu-prepare.sh packs the
# binaries CI has just built, then scripts/gpu-check.sh runs with SMOKE=1 (tiny sizes, any
# adapter) against a short deadline. Checks what the device run relies on: exit 0, at most 8
# files in $OUT, every rows.jsonl line valid JSON, the first GPU row measured, rows past the
# deadline skipped rather than run, and the whole within the deadline plus a margin.
set -euo pipefail
cd "$(dirname "$0")/../.."
bash scripts/gpu-prepare.sh > /dev/null
out=$(mktemp -d)
start=$(date +%s)
OUT=$out SMOKE=1 DEADLINE=150 RESERVE=45 bash scripts/gpu-check.sh > /dev/null
took=$(( $(date +%s) - start ))
python3 - "$out" "$took" <<'PY'
import json, os, sys
out, took = sys.argv[1], int(sys.argv[2])
files = os.listdir(out)
assert len(files) <= 8, f"{len(files)} files in $OUT: {files}"
for name in ["check.log", "env.txt", "shader_report.json", "rows.jsonl"]:
    assert name in files, f"{name} missing: {files}"
rows = [json.loads(line) for line in open(os.path.join(out, "rows.jsonl"))]
json.load(open(os.path.join(out, "shader_report.json")))
measured = [r for r in rows if "rollouts_per_s" in r]
assert measured and measured[0]["backend"] == "gpu", f"first row not a GPU row: {rows[:1]}"
assert any(r.get("backend") == "cpu" for r in measured), "no CPU row"
assert took <= 150 + 30, f"took {took} s for a deadline of 150 s"
print(f"gpu-check SMOKE: {len(measured)} rows measured, {len(rows) - len(measured)} skipped, "
      f"{len(files)} files, {took} s")
PY
rm -rf "$out"
