#!/usr/bin/env bash
# Prints the release image's flash and RAM use, read from the ELF, against the STM32F405's memories as
# src/layout.rs divides them, and checks that the flash erase loop (which runs from RAM while the flash
# stalls) calls or jumps to nothing outside itself. Exits non-zero when something does not fit or the
# loop reaches out. Needs llvm-size and llvm-objdump (Debian: apt-get install -y llvm).
#   footprint.sh [ELF]   (default: the release build's)
set -euo pipefail
cd "$(dirname "$0")"
elf=${1:-target/thumbv7em-none-eabihf/release/marionette-stm32f405}
for tool in llvm-size llvm-objdump llvm-nm llvm-objcopy; do
    command -v "$tool" >/dev/null || { echo "footprint.sh: $tool not found (apt-get install -y llvm)" >&2; exit 2; }
done
[ -f "$elf" ] || { echo "footprint.sh: no $elf (cargo build --release first)" >&2; exit 2; }

python3 - "$elf" <<'PY'
import re, subprocess, sys

elf = sys.argv[1]
def layout(name):
    text = open("src/layout.rs").read()
    m = re.search(r"pub const %s: u32 = ([^;]+);" % name, text)
    expr = re.sub(r"(?<=[0-9a-fA-Fx])_(?=[0-9a-fA-F])", "", m.group(1))
    return eval(expr, {}, {k: layout(k) for k in re.findall(r"[A-Z][A-Z_]+", expr)})

sections = {}
for line in subprocess.run(["llvm-size", "-A", elf], capture_output=True, text=True, check=True).stdout.splitlines():
    parts = line.split()
    if len(parts) == 3 and parts[1].isdigit():
        sections[parts[0]] = int(parts[1])
vectors = sections.get(".vector_table", 0)
code = sum(sections.get(s, 0) for s in (".text", ".rodata", ".data"))
sram = sum(sections.get(s, 0) for s in (".data", ".bss", ".uninit"))
ccm = sections.get(".ccmram", 0)
code_len, sram_len, ccm_len = layout("CODE_LEN"), layout("SRAM_LEN"), layout("CCM_LEN")
volatile = layout("VOLATILE_LEN")
print(f"flash, vector table (sector 0): {vectors} of {layout('VECTORS_LEN')} bytes")
print(f"flash, code (sectors 4-5): {code} of {code_len} bytes ({100 * code / code_len:.1f} %): "
      f"text {sections.get('.text', 0)}, rodata {sections.get('.rodata', 0)}, data initialisers {sections.get('.data', 0)}")
print(f"flash, key store (sectors 1-2): 2 x {layout('KEY_REGION')} bytes, not part of the image")
print(f"flash, tables (sectors 6-11): {layout('TABLES_LEN')} bytes: 2 x {layout('MODEL_SLOT')} model slots, 2 x {layout('MOTOR_SLOT')} motor slots")
print(f"SRAM: {sram} of {sram_len} bytes static ({100 * sram / sram_len:.1f} %): data {sections.get('.data', 0)}, "
      f"bss {sections.get('.bss', 0)}, uninit {sections.get('.uninit', 0)} (of which the volatile store {volatile}); "
      f"stack {sram_len - sram} bytes")
print(f"CCM: {ccm} of {ccm_len} bytes")
failed = []
if code > code_len: failed.append("the code outgrows sectors 4-5")
if vectors > layout("VECTORS_LEN"): failed.append("the vector table outgrows sector 0")
if sram > sram_len: failed.append("static RAM exceeds the SRAM")
if ccm > ccm_len: failed.append("CCM overflows")
if sram_len - sram < 16 * 1024: failed.append("less than 16 KiB left for the stack")

# The erase loop: every branch must stay inside it, and nothing may be called.
nm = subprocess.run(["llvm-nm", "-S", elf], capture_output=True, text=True, check=True).stdout
sym = next((l.split() for l in nm.splitlines() if "erase_sector_in_ram" in l and "Thunk" not in l), None)
if sym is None:
    failed.append("no erase_sector_in_ram symbol")
else:
    start, size = int(sym[0], 16), int(sym[1], 16)
    if not 0x2000_0000 <= start < 0x2000_0000 + sram_len:
        failed.append(f"erase_sector_in_ram is at {start:#x}, not in SRAM")
    dis = subprocess.run(["llvm-objdump", "-d", f"--start-address={start}", f"--stop-address={start + size}", elf],
                         capture_output=True, text=True, check=True).stdout
    for line in dis.splitlines():
        m = re.match(r"\s*([0-9a-f]+):\s+(?:[0-9a-f]{2} )+\s*(\S+)\s*(.*)", line)
        if not m:
            continue
        op, args = m.group(2), m.group(3)
        if op.startswith("bl") or (op.startswith("bx") and "lr" not in args):
            failed.append(f"erase loop calls out: {line.strip()}")
        elif op.startswith(("b", "cb")) and not op.startswith(("bic", "bfc", "bfi")):
            t = re.search(r"0x([0-9a-f]+)", args)
            if t and not start <= int(t.group(1), 16) < start + size:
                failed.append(f"erase loop jumps out: {line.strip()}")
    print(f"erase loop: {size} bytes at {start:#x} (SRAM), no call or jump out" if not any("erase" in f for f in failed) else "")
# The images for the chip's DFU boot loader: the vector table for sector 0 and the code for sectors 4-5,
# two files so that DFU never writes the key store in sectors 1-3.
for part, args, size, addr in (("vectors", ["-j", ".vector_table"], vectors, 0x0800_0000),
                               ("code", ["-j", ".text", "-j", ".rodata", "-j", ".data"], code, layout("CODE_BASE"))):
    path = f"{elf}.{part}.bin"
    subprocess.run(["llvm-objcopy", "-O", "binary", *args, elf, path], check=True)
    got = len(open(path, "rb").read())
    print(f"DFU image {part}: {path}, {got} bytes, for {addr:#010x}")
    # objcopy keeps the alignment padding between sections (at most 7 bytes before each of two).
    if not size <= got <= size + 16:
        failed.append(f"{path} is {got} bytes, not {size} (plus alignment padding)")
if failed:
    print("footprint.sh: " + "; ".join(failed), file=sys.stderr)
    sys.exit(1)
PY
