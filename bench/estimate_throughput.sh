#!/usr/bin/env bash
# `canekf estimate` (default bank filter and --filter paper) against `canekf info` on the same
# log, in the same run: the estimate benchmark log of issue #12 (bench/gen_estimate_bench.py:
# simulated stops with wheel speeds, brake and acceleration at 100 Hz among 27 other ids,
# N frames, about N/10 wheel-speed samples). Prints best-of-RUNS wall and user times, the
# ratios to `info`, ns per frame read (info) and ns per filter update (estimate's time less
# info's, per wheel-speed sample and per class filter), and peak RSS (/usr/bin/time).
#
# usage: bench/estimate_throughput.sh            (N=1000000 frames, RUNS=3)
#        N=200000 RUNS=5 bench/estimate_throughput.sh
#        BIN=path/canekf BEFORE=other/canekf bench/estimate_throughput.sh
#          (time a given binary instead of building; BEFORE also times another build's
#          default estimate in the same run, for a before/after ratio)
# needs: cargo, /usr/bin/time, CANEKF_PYTHON (or python3) for the generator.
set -euo pipefail
cd "$(dirname "$0")/.."
N=${N:-1000000}
RUNS=${RUNS:-3}
PY=${CANEKF_PYTHON:-python3}
WORK=${BENCH_DIR:-target/bench}
mkdir -p "$WORK"
[ -x /usr/bin/time ] || { echo "needs /usr/bin/time (apt-get install time)" >&2; exit 2; }
if [ -z "${BIN:-}" ]; then
    cargo build --release --quiet
    BIN=target/release/canekf
fi
LOG=$WORK/estimate-$N.log
[ -s "$LOG" ] || "$PY" bench/gen_estimate_bench.py "$BIN" "$LOG" "$N" "$((N / 10))"
W=$(grep -c ' 1A0#' "$LOG")

# best NAME CMD...: best-of-RUNS wall and user seconds and the peak RSS, as "wall user kb".
best() {
    local b="" out
    for ((i = 0; i < RUNS; i++)); do
        out=$(/usr/bin/time -f "%e %U %M" "$@" 2>&1 >/dev/null | tail -n 1)
        if [ -z "$b" ] || awk -v a="$out" -v b="$b" 'BEGIN { split(a, x, " "); split(b, y, " "); exit !(x[1] < y[1]) }'; then
            b=$out
        fi
    done
    echo "$b"
}
info=$(best "$BIN" info "$LOG")
bank=$(best "$BIN" estimate "$LOG" -q -o /dev/null)
paper=$(best "$BIN" estimate "$LOG" -q --filter paper --surface dry-asphalt -o /dev/null)
before=""
[ -n "${BEFORE:-}" ] && before=$(best "$BEFORE" estimate "$LOG" -q -o /dev/null)
awk -v n="$N" -v w="$W" -v runs="$RUNS" -v i="$info" -v b="$bank" -v p="$paper" -v o="$before" 'BEGIN {
    split(i, I, " "); split(b, B, " "); split(p, P, " ");
    printf "estimate throughput: %d frames, %d wheel-speed samples (best of %d)\n", n, w, runs;
    printf "%-34s %9s %9s %9s %10s\n", "", "wall s", "user s", "x info", "peak MB";
    printf "%-34s %9.3f %9.3f %9.1f %10.1f\n", "canekf info", I[1], I[2], 1, I[3] / 1024;
    printf "%-34s %9.3f %9.3f %9.1f %10.1f\n", "canekf estimate (bank)", B[1], B[2], B[1] / I[1], B[3] / 1024;
    printf "%-34s %9.3f %9.3f %9.1f %10.1f\n", "canekf estimate --filter paper", P[1], P[2], P[1] / I[1], P[3] / 1024;
    printf "ns per frame read (info, user): %.0f\n", I[2] * 1e9 / n;
    printf "ns per wheel-speed sample, estimate less info (user): bank %.0f (%.0f per class filter), paper %.0f\n",
        (B[2] - I[2]) * 1e9 / w, (B[2] - I[2]) * 1e9 / w / 4, (P[2] - I[2]) * 1e9 / w;
    if (o != "") {
        split(o, O, " ");
        printf "%-34s %9.3f %9.3f %9.1f %10.1f\n", "BEFORE: canekf estimate (bank)", O[1], O[2], O[1] / I[1], O[3] / 1024;
        printf "bank estimate, this build against BEFORE: %.3f wall, %.3f user\n", B[1] / O[1], B[2] / O[2];
    }
}'
