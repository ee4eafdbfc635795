#!/usr/bin/env bash
# The bounded fuzz campaign: every target of fuzz/src for FUZZ_SECONDS seconds (default 20) under AFL++,
# coverage-guided on the stable toolchain through cargo-afl (which builds AFL++ from the source it ships
# and instruments with rustc's SanitizerCoverage pass; no nightly needed). Installs cargo-afl when missing.
# Prints executions, paths found and crashes per target; exits 1 when any target crashed, with the crashing
# inputs copied to target/fuzz-findings/<target>/ (add each to fuzz/corpus/<target>/ with its fix).
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${FUZZ_SECONDS:-20}"
afl_version=0.18.2

# Installing cargo-afl builds AFL++ from source: it needs make and a C compiler.
if ! command -v make >/dev/null || ! command -v cc >/dev/null; then
    apt-get update
    apt-get install -y make gcc
fi
if ! cargo afl --version 2>/dev/null | grep -q "$afl_version"; then
    cargo install cargo-afl --locked --version "$afl_version"
fi
# cargo-afl builds AFL++ when it is installed; build it if that did not happen for this toolchain.
if ! config="$(cargo afl config --build 2>&1)" && ! grep -q "already built" <<<"$config"; then
    echo "$config" >&2
    exit 1
fi

# Instrumented builds get their own target folder, so they do not invalidate the workspace's.
CARGO_TARGET_DIR=target/afl cargo afl build --release -p marionette-fuzz --features afl --bin afl-target
bin=target/afl/release/afl-target
cargo run --release -q -p marionette-fuzz --bin fuzz-seeds -- target/fuzz-work/seeds

work=target/fuzz-work
findings=target/fuzz-findings
rm -rf "$work/in" "$work/out" "$findings"
mkdir -p "$work/out"
# (Not AFL_SKIP_BIN_CHECK: afl-fuzz finds the persistent-mode marker by checking the binary.)
export AFL_NO_UI=1 AFL_SKIP_CPUFREQ=1 AFL_I_DONT_CARE_ABOUT_MISSING_CRASHES=1 AFL_NO_AFFINITY=1
printf '%-11s %10s %9s %7s %7s %6s\n' target execs execs/s paths crashes hangs
crashed=0
for t in $("$bin" --list); do
    mkdir -p "$work/in/$t"
    cp fuzz/corpus/"$t"/* "$work/in/$t/"
    if [ -d "$work/seeds/$t" ]; then cp "$work/seeds/$t"/* "$work/in/$t/"; fi
    # -m: a 1 GiB address-space limit turns an allocation driven by a header into a crash (it aborts).
    timeout $((seconds + 60)) cargo afl fuzz -V "$seconds" -m 1024 -t 2000 \
        -i "$work/in/$t" -o "$work/out/$t" -- "$bin" "$t" >"$work/$t.log" 2>&1 || {
        echo "afl-fuzz failed on $t:"; tail -n 20 "$work/$t.log"; exit 1; }
    stats="$work/out/$t/default/fuzzer_stats"
    get() { awk -v k="$1" '$1 == k { print $3 }' "$stats"; }
    printf '%-11s %10s %9s %7s %7s %6s\n' "$t" "$(get execs_done)" "$(get execs_per_sec)" \
        "$(get corpus_count)" "$(get saved_crashes)" "$(get saved_hangs)"
    if [ "$(get saved_crashes)" != "0" ]; then
        crashed=1
        mkdir -p "$findings/$t"
        cp "$work/out/$t/default/crashes"/id:* "$findings/$t/"
    fi
done
if [ "$crashed" = 1 ]; then
    # A CI log is often all there is of a finding: print each crash's panic and its bytes (base64), so it can
    # be reproduced with `base64 -d > f && cargo run --release -p marionette-fuzz --bin fuzz-replay -- TARGET f`.
    for dir in "$findings"/*/; do
        t="$(basename "$dir")"
        for f in "$dir"id:*; do
            echo "--- $t: $(basename "$f")" >&2
            cargo run --release -q -p marionette-fuzz --bin fuzz-replay -- "$t" "$f" 2>&1 \
                | grep -A 3 -m 1 "panicked at" >&2 || true
            head -c 4096 "$f" | base64 -w 0 >&2
            echo >&2
        done
    done
    echo "fuzz: crashes found; the inputs are in $findings/" >&2
    exit 1
fi
echo "fuzz: no crashes"
