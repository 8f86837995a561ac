"""Codec-only timing of cantools for bench/decode_throughput.sh: frames already in memory,
`db.decode_message(frame_id, data)` per frame. Prints `all_ns_per_frame=… frames=…`.

usage: python codec_cantools.py BENCH.dbc BENCH.log [MAX_FRAMES]
"""
import sys
import time

import cantools

db = cantools.database.load_file(sys.argv[1])
limit = int(sys.argv[3]) if len(sys.argv) > 3 else None
frames = []
with open(sys.argv[2]) as f:
    for line in f:
        _, _, fr = line.split()
        fid, data = fr.split("#")
        frames.append((int(fid, 16), bytes.fromhex(data)))
        if limit and len(frames) >= limit:
            break
t = time.perf_counter()
for fid, data in frames:
    db.decode_message(fid, data)
dt = time.perf_counter() - t
print(f"all_ns_per_frame={dt / len(frames) * 1e9:.1f} frames={len(frames)}")
