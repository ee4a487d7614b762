"""Ctrl-C: SIGINT sent to a Python process in a long call raises KeyboardInterrupt there and
leaves no half-written run folder (no folder, no `.partial`, no `.lock`).

The library stops at its next safe point (between CE iterations, sectors and study runs);
where a build honours the stop only at the end of the work, the call still raises
KeyboardInterrupt and writes nothing."""

import signal
import subprocess
import sys
import time

# Long enough (about 2 s for `minimise`, 20 s for `run`, measured 2026-12-24) that the stop
# lands mid-call: with the stopping screen most candidates of a 6-landmark sector are
# rejected before their rollout, and the whole call fit inside the binding's 50 ms poll.
SCRIPT = r"""
import sys
import ceslam

c = ceslam.Config()
for k, v in {"landmarks.count": 30, "planner.candidates": 4000, "planner.iterations": 60, "planner.tolerance": 0.0}.items():
    c.set(k, v)

def progress(event, info):
    if event == "ce_iteration":
        print("working", flush=True)

try:
    if sys.argv[2] == "run":
        ceslam.run(c, backend="cpu", threads=1, out=sys.argv[1], progress=progress)
    else:
        ceslam.minimise(ceslam.SectorProblem(c), ceslam.Evaluator("cpu", threads=1), progress=progress)
except KeyboardInterrupt:
    print("KeyboardInterrupt", flush=True)
    sys.exit(130)
print("finished", flush=True)
"""


def interrupt(tmp, what):
    out = tmp / "run"
    p = subprocess.Popen(
        [sys.executable, "-c", SCRIPT, str(out), what],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    line = p.stdout.readline()
    assert line.strip() == "working", (line, p.stderr.read())
    start = time.perf_counter()
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=120)
    return p.returncode, stdout, stderr, out, time.perf_counter() - start


def test_ctrl_c_stops_a_run_and_leaves_no_folder(tmp):
    rc, stdout, stderr, out, _ = interrupt(tmp, "run")
    assert rc == 130, (stdout, stderr)
    assert "KeyboardInterrupt" in stdout
    assert "finished" not in stdout
    leftovers = sorted(p.name for p in tmp.iterdir())
    assert leftovers == [], leftovers
    assert not out.exists()


def test_ctrl_c_stops_minimise(tmp):
    rc, stdout, stderr, _, _ = interrupt(tmp, "minimise")
    assert rc == 130, (stdout, stderr)
    assert "KeyboardInterrupt" in stdout
