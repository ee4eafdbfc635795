#!/usr/bin/env bash
# Measures `marionette web` with a person at the page (headless Chromium driven by
# tests/python/browser_session.py, as in the browser test): the time from pen-up to the robot's guess on the
# page (on the page's clock: its pen-up handler to the guess's arrival) with the device holding 64 models
# (320 demonstrations of data/dollar1/classes.jsonl taught first with the oracle: WM 17 + LTM 47 = 64), and how early in a stroke the
# device's guess settles on its final answer (median fraction of the stroke; the device reports after every
# frame here). Draws held-out demonstrations of the same file. Prints figures; asserts nothing.
# Usage: bench/web_latency.sh [TAUGHT_DEMOS] [DRAWN_DEMOS] (NO_BUILD=1: use the binaries already in target/release)
set -euo pipefail
cd "$(dirname "$0")/.."
taught=${1:-320}
drawn=${2:-30}
[ -n "${NO_BUILD:-}" ] || cargo build --release -q -p marionette-cli -p marionette-hil-sim
py=${MARIONETTE_PYTHON:-$(./scripts/python-env.sh | tail -n 1)}
m=$PWD/target/release/marionette
out=$(mktemp -d)
./target/release/hil-sim --serial "$out/serial" --can "$out/can" --provisioning >"$out/sim.log" 2>&1 &
sim=$!
trap 'kill $sim 2>/dev/null || true; rm -rf "$out"' EXIT
for _ in $(seq 100); do [ -e "$out/serial" ] && break; sleep 0.1; done
"$m" keygen --out "$out/key" >/dev/null
"$m" provision --port "$out/serial" --key "$out/key" >/dev/null
export MARIONETTE_KEY="$out/key"
python3 - "$taught" "$drawn" "$out" <<'PY'
import json, random, sys
taught, drawn, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
lines = open("data/dollar1/classes.jsonl").read().splitlines()
random.Random(1).shuffle(lines)
open(f"{out}/taught.jsonl", "w").write("\n".join(lines[:taught]) + "\n")
open(f"{out}/drawn.jsonl", "w").write("\n".join(lines[taught:taught + drawn]) + "\n")
PY
echo "teaching $taught demonstrations of classes.jsonl through hil-sim..." >&2
"$m" teach --port "$out/serial" --data "$out/taught.jsonl" --memory "$out/memory.json" --seed 1 \
    --timeout-ms 2000 2>/dev/null | tail -n 2 >&2
"$py" tests/python/browser_session.py --marionette "$m" --port "$out/serial" --memory "$out/memory.json" \
    --demos "$out/drawn.jsonl" --out "$out/report.json" --server-log "$out/server.log" --report-every 1 \
    --odd-rate >&2
python3 - "$out" <<'PY'
import json, statistics, sys
out = sys.argv[1]
memory = json.load(open(f"{out}/memory.json"))["memory"]
r = json.load(open(f"{out}/report.json"))["demos"]
lat = sorted(e["pen_up_to_question_ms"] for e in r if e["pen_up_to_question_ms"] is not None)
settled = [e["settled"] for e in r if e["settled"] is not None]
print(f"memory after drawing: {len(memory['models'])} models (the device holds at most 64)")
print(f"pen-up to the guess on the page: median {statistics.median(lat):.0f} ms, "
      f"90th percentile {lat[int(0.9 * (len(lat) - 1))]:.0f} ms, worst {lat[-1]:.0f} ms over {len(lat)} strokes (goal <= 150 ms)")
def med(key):
    v = [e[key] for e in r if e.get(key) is not None]
    return f"{statistics.median(v):.0f} ms" if v else "-"
print(f"  of which (medians, the page's clock): the last early guess {med('pen_up_to_last_early_ms')} after pen-up "
      f"(the stream's backlog), the stroke back after the device's final ranking {med('pen_up_to_stroke_ms')}, "
      f"the guess after the host's search {med('pen_up_to_question_ms')}")
print(f"the device's guess settles on its final answer at a median {100 * statistics.median(settled):.0f} % "
      f"of the stroke ({len(settled)} strokes, a guess after every frame)")
PY
