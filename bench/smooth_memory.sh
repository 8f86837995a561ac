#!/usr/bin/env bash
# Peak memory of `canekf estimate --smooth` (RTS over the stored forward pass) against the
# plain forward run, on (1) twelve simulated stops one after another — dry, wet, cobblestone,
# snow × 3, 2 s apart — and (2) one long snow stop from 40 m/s (a single smoothing segment).
# Prints peak RSS (GNU time %M) and the memory per frame of the longest segment.
# Usage: bench/smooth_memory.sh   (builds the release binary)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q
bin=target/release/canekf
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
t=0
i=1
: > "$tmp/stops.log"
for round in 1 2 3; do
    for s in dry-asphalt wet-asphalt cobblestone snow; do
        "$bin" simulate --surface "$s" --seed "$i" --start-time "$t" -q -o "$tmp/one.log"
        cat "$tmp/one.log" >> "$tmp/stops.log"
        last=$(tail -n 1 "$tmp/one.log" | sed -E 's/^\(([0-9.]+)\).*/\1/')
        t=$(awk -v a="$last" 'BEGIN { printf "%.6f", a + 2.0 }')
        i=$((i + 1))
    done
done
"$bin" simulate --surface snow --v0 40 --duration 60 -q -o "$tmp/long.log"
peak() { /usr/bin/time -f %M "$@" 2>&1 >/dev/null | tail -n 1; }
for log in stops long; do
    n=$(wc -l < "$tmp/$log.log")
    plain=$(peak "$bin" estimate "$tmp/$log.log" -q -o /dev/null)
    smooth=$(peak "$bin" estimate "$tmp/$log.log" -q --smooth -o /dev/null)
    awk -v l="$log" -v n="$n" -v a="$plain" -v b="$smooth" \
        'BEGIN { printf "%s: %d frames; peak RSS forward %.1f MB, --smooth %.1f MB\n", l, n, a / 1024, b / 1024 }'
done
# The long stop is one segment: (smooth − forward) / frames is the per-frame cost.
n=$(wc -l < "$tmp/long.log")
plain=$(peak "$bin" estimate "$tmp/long.log" -q -o /dev/null)
smooth=$(peak "$bin" estimate "$tmp/long.log" -q --smooth -o /dev/null)
awk -v a="$plain" -v b="$smooth" -v n="$n" 'BEGIN { printf "smoothing memory per frame of the longest segment: %.2f KB\n", (b - a) / n }'
