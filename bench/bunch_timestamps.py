#!/usr/bin/env python3
"""Re-time a candump log as a stalling bus or host would deliver it: with probability P per
frame a stall of up to DMAX seconds begins, and one stall of DMAX starts at T_FORCE seconds
after the first frame; frames due during a stall arrive bunched at its end, 20-120 us apart.

Usage: bench/bunch_timestamps.py SRC.log DST.log SEED P DMAX T_FORCE
e.g.   bench/bunch_timestamps.py sample_logs/cobblestone.log /tmp/st.log 1 0.03 0.03 0.2
then   canekf estimate /tmp/st.log -o /dev/null --summary s.json
"""
import random
import re
import sys

src, dst, seed, p, dmax, t_force = sys.argv[1:7]
seed, p, dmax, t_force = int(seed), float(p), float(dmax), float(t_force)
random.seed(seed)
rows = []
with open(src) as f:
    for line in f:
        m = re.match(r"\((\d+\.\d+)\)(.*)", line)
        if m:
            rows.append((float(m.group(1)), m.group(2)))
t0 = rows[0][0]
out, stall_end, last, forced = [], -1.0, -1.0, False
for t, rest in rows:
    if random.random() < p:
        stall_end = max(stall_end, t + random.uniform(0.001, dmax))
    if not forced and t - t0 >= t_force:
        stall_end, forced = t + dmax, True
    tt = max(t, stall_end)
    tt = max(tt, last + 0.00002) + random.uniform(0, 0.0001)
    last = tt
    out.append("(%.6f)%s\n" % (tt, rest))
with open(dst, "w") as f:
    f.writelines(out)
