"""Generate the decode benchmark inputs: a 30-message DBC and an N-frame candump log.

usage: python gen_decode_bench.py OUT_DIR [N_FRAMES]

Writes OUT_DIR/bench.dbc and OUT_DIR/bench.log (deterministic: fixed seed). Messages mix Intel
and Motorola, signed and unsigned, scaled signals; three carry the signals the benchmark
exports (WheelSpeeds.WhlSpd_FL km/h Motorola, Brake.BrkPrs bar Intel, Accel.LongAcc signed).
Frames cycle through the messages with 1 ms spacing, like a busy 500 kbit/s bus.
"""
import os
import random
import sys

out_dir = sys.argv[1]
n = int(sys.argv[2]) if len(sys.argv) > 2 else 1_000_000
rng = random.Random(653)

messages = []  # (name, id, extended, size, [signal lines])
messages.append(("WheelSpeeds", 0x0AA, False, 8, [
    ' SG_ WhlSpd_FR : 7|16@0+ (0.01,-67.67) [0|250] "km/h" Rx',
    ' SG_ WhlSpd_FL : 23|16@0+ (0.01,-67.67) [0|250] "km/h" Rx',
    ' SG_ WhlSpd_RR : 39|16@0+ (0.01,-67.67) [0|250] "km/h" Rx',
    ' SG_ WhlSpd_RL : 55|16@0+ (0.01,-67.67) [0|250] "km/h" Rx',
]))
messages.append(("Brake", 0x224, False, 8, [
    ' SG_ BrkPrs : 0|12@1+ (0.1,0) [0|409.5] "bar" Rx',
    ' SG_ BrkTrq : 12|14@1+ (1,0) [0|16383] "N.m" Rx',
    ' SG_ BrkSw : 26|1@1+ (1,0) [0|1] "" Rx',
    ' SG_ BrkCnt : 56|4@1+ (1,0) [0|15] "" Rx',
    ' SG_ BrkCrc : 60|4@1+ (1,0) [0|15] "" Rx',
]))
messages.append(("Accel", 0x18FF0A01, True, 8, [
    ' SG_ LongAcc : 0|16@1- (0.001,0) [-32.768|32.767] "m/s^2" Rx',
    ' SG_ LatAcc : 16|16@1- (0.001,0) [-32.768|32.767] "m/s^2" Rx',
    ' SG_ YawRate : 39|16@0- (0.01,0) [-327.68|327.67] "deg/s" Rx',
]))
used = {m[1] for m in messages}
while len(messages) < 30:
    i = len(messages)
    ext = rng.random() < 0.3
    fid = rng.randrange(0x800, 0x1FFFFFFF) if ext else rng.randrange(0x800)
    if fid in used:
        continue
    used.add(fid)
    sigs = []
    # One byte order per message, so the linear bit ranges below cannot overlap.
    motorola = rng.random() < 0.5
    bit = 0
    j = 0
    while bit < 64:
        length = rng.choice([1, 2, 4, 8, 10, 12, 16])
        if bit + length > 64:
            break
        signed = rng.choice("+-")
        scale = rng.choice(["1", "0.1", "0.01", "0.5", "0.125"])
        offset = rng.choice(["0", "0", "-40", "100"])
        if not motorola:
            start = bit
            order = 1
        else:
            # Motorola: `bit` counts from the MSB of byte 0; the DBC start bit is that MSB in
            # sawtooth numbering.
            start = 8 * (bit // 8) + 7 - bit % 8
            order = 0
        sigs.append(f' SG_ S{j} : {start}|{length}@{order}{signed} ({scale},{offset}) [0|0] "" Rx')
        bit += length
        j += 1
    messages.append((f"Msg{i}", fid, ext, 8, sigs))

os.makedirs(out_dir, exist_ok=True)
with open(os.path.join(out_dir, "bench.dbc"), "w") as f:
    f.write('VERSION ""\n\nNS_ :\n\nBS_:\n\nBU_: Tx Rx\n\n')
    for name, fid, ext, size, sigs in messages:
        raw = fid | 0x80000000 if ext else fid
        f.write(f"BO_ {raw} {name}: {size} Tx\n")
        f.write("\n".join(sigs) + "\n\n")

ids = [(f"{fid:08X}" if ext else f"{fid:03X}") for _, fid, ext, _, _ in messages]
t = 1_700_000_000_000_000
with open(os.path.join(out_dir, "bench.log"), "w") as f:
    for k in range(n):
        t += 1000
        data = rng.getrandbits(64).to_bytes(8, "little").hex().upper()
        f.write(f"({t // 1_000_000}.{t % 1_000_000:06d}) can0 {ids[k % 30]}#{data}\n")
