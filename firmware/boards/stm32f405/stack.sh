#!/usr/bin/env bash
# Measures the release image's stack high-water mark under QEMU netduinoplus2: boots the image unchanged
# (qemu.sh), gives it a key, teaches it demonstrations of data/dollar1/relational.jsonl through `marionette teach`
# (every request signed: uploads, table activation with its tag check, demonstrations scored frame by frame
# with early guesses), recalls more, then reads the stack region (from the end of the statics, __euninit,
# to _stack_start) through QMP. QEMU's RAM starts zeroed and nothing but the stack writes there, so the
# lowest non-zero word is the deepest the stack has been (a frame whose deepest words were written as zeros
# would be undercounted by those words). Prints stack_bytes, stack_touched_bytes and stack_margin_bytes;
# exits non-zero when the margin is below 1 KiB.
#   stack.sh [TEACH_DEMOS [RECALL_DEMOS]]   (default 12 and 6; needs `cargo build --release -p marionette-cli`
#                                           at the repository root and `cargo build --release` here)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../../.." && pwd)
teach_n=${1:-12}
recall_n=${2:-6}
elf=$here/target/thumbv7em-none-eabihf/release/marionette-stm32f405
cli=$root/target/release/marionette
data=$root/data/dollar1/relational.jsonl
for f in "$elf" "$cli" "$data"; do
    [ -f "$f" ] || { echo "stack.sh: no $f" >&2; exit 2; }
done
for tool in llvm-nm qemu-system-arm; do
    command -v "$tool" >/dev/null || { echo "stack.sh: $tool not found (apt-get install -y llvm qemu-system-arm)" >&2; exit 2; }
done
sym() { llvm-nm "$elf" | sed -n "s/^\([0-9a-f]*\) . $1\$/\1/p"; }
low=$((16#$(sym __euninit)))
top=$((16#$(sym _stack_start)))

dir=$(mktemp -d "${TMPDIR:-/tmp}/marionette-stack.XXXXXX")
board_pid=
cleanup() {
    if [ -n "$board_pid" ] && kill -0 "$board_pid" 2>/dev/null; then
        kill "$board_pid" 2>/dev/null || true
        wait "$board_pid" 2>/dev/null || true
    fi
    rm -rf "$dir"
}
trap cleanup EXIT

"$here/qemu.sh" "$elf" >"$dir/board.out" &
board_pid=$!
for _ in $(seq 200); do
    grep -q '^ready' "$dir/board.out" 2>/dev/null && grep -q '^qmp ' "$dir/board.out" && break
    kill -0 "$board_pid" 2>/dev/null || { echo "stack.sh: qemu.sh exited: $(cat "$dir/board.out")" >&2; exit 1; }
    sleep 0.1
done
serial=$(sed -n 's/^serial //p' "$dir/board.out")
qmp=$(sed -n 's/^qmp //p' "$dir/board.out")
[ -n "$serial" ] && [ -n "$qmp" ] || { echo "stack.sh: qemu.sh printed no serial/qmp line" >&2; exit 1; }

# Demonstrations of every concept, taught and then recalled (others than the taught ones).
python3 - "$data" "$teach_n" "$recall_n" "$dir" <<'PY'
import json, sys
data, teach_n, recall_n, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
lines = [l for l in open(data) if l.strip()]
by = {}
for l in lines:
    by.setdefault(json.loads(l)["concept"], []).append(l)
order = [l for k in range(max(map(len, by.values()))) for c in sorted(by) for l in by[c][k:k + 1]]
open(f"{out}/teach.jsonl", "w").writelines(order[:teach_n])
open(f"{out}/recall.jsonl", "w").writelines(order[teach_n:teach_n + recall_n])
PY
timeout_ms=20000
"$cli" keygen --out "$dir/board.key" >/dev/null
"$cli" provision --port "$serial" --timeout-ms "$timeout_ms" --key "$dir/board.key" >/dev/null
MARIONETTE_KEY=$dir/board.key timeout 1200 "$cli" teach --port "$serial" --timeout-ms "$timeout_ms" \
    --data "$dir/teach.jsonl" --memory "$dir/memory.json" >/dev/null
MARIONETTE_KEY=$dir/board.key timeout 600 "$cli" recall --json --port "$serial" --timeout-ms "$timeout_ms" \
    --data "$dir/recall.jsonl" >"$dir/recall.json"

python3 - "$qmp" "$low" "$top" <<'PY'
import json, re, socket, sys
path, low, top = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
s = socket.socket(socket.AF_UNIX)
s.connect(path)
f = s.makefile("rw")
def call(cmd):
    f.write(json.dumps(cmd) + "\n"); f.flush()
    while True:
        r = json.loads(f.readline())
        if "return" in r or "error" in r:
            return r
json.loads(f.readline())  # greeting
call({"execute": "qmp_capabilities"})
words = []
at = low
while at < top:
    n = min(1024, (top - at) // 4)
    r = call({"execute": "human-monitor-command", "arguments": {"command-line": f"xp /{n}wx {at:#x}"}})
    got = re.findall(r"0x([0-9a-f]{8})(?!:)", r["return"])
    assert len(got) == n, r
    words += [int(w, 16) for w in got]
    at += 4 * n
deepest = next((low + 4 * i for i, w in enumerate(words) if w != 0), top)
size, touched = top - low, top - deepest
print(f"stack_bytes: {size} (from {low:#x} to {top:#x})")
print(f"stack_touched_bytes: {touched}")
print(f"stack_margin_bytes: {size - touched}")
if size - touched < 1024:
    print("stack.sh: less than 1 KiB of stack margin", file=sys.stderr)
    sys.exit(1)
PY
