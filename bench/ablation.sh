#!/usr/bin/env bash
# Measures the learner's choices where the paper is silent or loses (host/README.md): each configuration of
# the paper's rules is cross-validated (5 folds) with seeds 1..N on the bundled relational sample, and the
# mean accuracy over the seeds is printed. Usage: bench/ablation.sh [SEEDS] [DATA]
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=${1:-5}
data=${2:-data/dollar1/relational.jsonl}
cargo build --release -q -p marionette-cli
m=target/release/marionette
out=$(mktemp -d)
configs=(
  ""
  "--init kmeans-gmm"
  "--ll-min per-frame"
  "--init kmeans-gmm --ll-min per-frame"
  "--topology ergodic"
  "--max-jump 2"
  "--scale-to 100"
  "--resample-hz 40"
  "--cov-floor 0.01"
  "--cov-floor 0.2"
)
printf '%-40s %10s %8s %8s %8s\n' "configuration" "accuracy" "min" "WM" "LTM"
for c in "${configs[@]}"; do
  accs=()
  wm=()
  ltm=()
  for s in $(seq 1 "$seeds"); do
    # shellcheck disable=SC2086
    $m eval --data "$data" --seed "$s" --out "$out" --no-baselines --rules paper $c >/dev/null 2>&1
    read -r a w l < <(python3 -c "import json;r=json.load(open('$out/report.json'));print(r['accuracy']['mean'],r['wm_size']['mean'],r['ltm_size']['mean'])")
    accs+=("$a"); wm+=("$w"); ltm+=("$l")
  done
  python3 - "$c" "${accs[*]}" "${wm[*]}" "${ltm[*]}" <<'PY'
import sys
name, a, w, l = sys.argv[1], *[list(map(float, x.split())) for x in sys.argv[2:]]
mean = lambda v: sum(v) / len(v)
print(f"{name or '(defaults)':40s} {100*mean(a):9.2f}% {100*min(a):7.2f}% {mean(w):8.1f} {mean(l):8.1f}")
PY
done
rm -rf "$out"
