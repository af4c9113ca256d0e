#!/usr/bin/env python3
"""Per-instruction counts of the functions whose name contains a substring, from a callgrind file
written with --dump-instr=yes --dump-line=no, each with objdump's disassembly.

Usage: callgrind-instr.py OUT SUBSTRING BINARY [TOP] [seq]
  the TOP (default 80) hottest instructions, or with `seq` every instruction in address order.
Counts equal to a loop's trip count (fragments, probes, samples) pick out that loop's path: sum
them per distinct count to see the instructions per fragment, per probe, per sample.
A development tool (docs/performance.md, "How to measure"); nothing in the build or tests runs it."""
import re, subprocess, sys
path, pat, binary = sys.argv[1], sys.argv[2], sys.argv[3]
top = int(sys.argv[4]) if len(sys.argv) > 4 else 80
with open(path) as f:
    head = f.read(4096)
if 'positions: instr' not in head or 'positions: instr line' in head:
    sys.exit(f"{path}: not written with --dump-instr=yes --dump-line=no")
names = {}
cost = {}
cur = None
addr = 0
skip = False
for line in open(path):
    line = line.rstrip('\n')
    m = re.match(r'^fn=\((\d+)\)(?: (.*))?$', line)
    if m:
        if m.group(2): names[m.group(1)] = m.group(2)
        cur = names.get(m.group(1), '')
        continue
    if re.match(r'^(cfn|cfi|cob|fi|fe|fl|ob)=', line):
        m = re.match(r'^cfn=\((\d+)\)(?: (.*))?$', line)
        if m and m.group(2): names[m.group(1)] = m.group(2)
        continue
    if line.startswith('calls='):
        skip = True
        # the calls line has target position; next line is inclusive cost at call-site pos
        continue
    m = re.match(r'^(0x[0-9a-f]+|\+\d+|-\d+|\*)\s+(\d+)', line)
    if m:
        p = m.group(1)
        if p.startswith('0x'): addr = int(p, 16)
        elif p[0] in '+-': addr += int(p)
        if skip:
            skip = False
            continue
        if cur and pat in cur:
            cost[addr] = cost.get(addr, 0) + int(m.group(2))
tot = sum(cost.values())
print(f"total exclusive {tot:,}")
hot = sorted(cost.items(), key=lambda x: -x[1])[:top]
lo, hi = min(cost), max(cost)
dis = subprocess.run(['objdump', '-d', '--no-show-raw-insn', '-C', f'--start-address={lo}', f'--stop-address={hi+16}', binary], capture_output=True, text=True).stdout
asm = {}
for l in dis.splitlines():
    m = re.match(r'^\s*([0-9a-f]+):\s+(.*)$', l)
    if m: asm[int(m.group(1), 16)] = m.group(2)
mode = sys.argv[5] if len(sys.argv) > 5 else 'hot'
if mode == 'seq':
    for a in sorted(cost):
        print(f"{a:x} {cost[a]:>12,} {asm.get(a,'?')}")
else:
    for a, c in hot:
        print(f"{a:x} {c:>12,} {asm.get(a,'?')}")
