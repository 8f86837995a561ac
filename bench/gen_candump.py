"""Write a reproducible candump log of N frames (default 1,000,000) to stdout: two buses, classic
standard and extended frames, some CAN FD, a few remote frames, 1 kHz-ish timing."""
import random
import sys

n = int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000
rnd = random.Random(42)
out = sys.stdout
t = 1_700_000_000_000_000
ids = [0x343, 0x5C0, 0x1A0, 0x0C8, 0x18FEF100, 0x0CF00400, 0x7DF, 0x123]
buf = []
for i in range(n):
    t += rnd.randint(50, 400)
    ch = "can0" if i % 3 else "can1"
    k = ids[i % len(ids)]
    idt = "%08X" % k if k > 0x7FF else "%03X" % k
    r = i % 50
    if r == 0:
        fr = idt + "#R8"
    elif r < 6:
        fr = idt + "##5" + "".join("%02X" % rnd.randrange(256) for _ in range(16))
    else:
        fr = idt + "#" + "".join("%02X" % rnd.randrange(256) for _ in range(8))
    buf.append("(%d.%06d) %s %s\n" % (t // 1_000_000, t % 1_000_000, ch, fr))
    if len(buf) == 10000:
        out.write("".join(buf))
        buf.clear()
out.write("".join(buf))
