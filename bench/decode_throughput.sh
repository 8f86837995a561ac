#!/usr/bin/env bash
# Decode throughput of `canekf decode` against the python-can + cantools script a user would
# write (bench/decode_cantools.py), measured in the same run on the same inputs:
# a 30-message DBC and an N-frame candump log (bench/gen_decode_bench.py), three chosen signals
# to a wide CSV. Also times the long layout (every signal) against `cantools decode`, the
# closest cantools command (text output, not CSV). Checks that the two CSVs agree.
#
# usage: bench/decode_throughput.sh            (N=1000000 frames, canekf best of RUNS=3)
#        N=200000 RUNS=5 bench/decode_throughput.sh
# needs: cargo; CANEKF_PYTHON (or python3) with cantools and python-can.
set -euo pipefail

N=${N:-1000000}
RUNS=${RUNS:-3}
PY=${CANEKF_PYTHON:-python3}
root=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

cargo build --release --quiet --manifest-path "$root/Cargo.toml" --bin canekf --example dbc_codec_bench
bin="$root/target/release/canekf"
"$PY" "$root/bench/gen_decode_bench.py" "$work" "$N"
dbc="$work/bench.dbc"
log="$work/bench.log"
sigs=(WheelSpeeds.WhlSpd_FL Brake.BrkPrs Accel.LongAcc)

now() { date +%s%N; }
# best wall time in ns of RUNS runs of "$@"
best() {
    local runs=$1 b=0 s e d
    shift
    for ((i = 0; i < runs; i++)); do
        s=$(now)
        "$@"
        e=$(now)
        d=$((e - s))
        if ((b == 0 || d < b)); then b=$d; fi
    done
    echo "$b"
}

sig_args=()
for s in "${sigs[@]}"; do sig_args+=(--signal "$s"); done

t_ours=$(best "$RUNS" "$bin" decode "$log" --dbc "$dbc" "${sig_args[@]}" -o "$work/ours.csv")
t_py=$(best 1 "$PY" "$root/bench/decode_cantools.py" "$log" "$dbc" "$work/theirs.csv" "${sigs[@]}")
"$PY" "$root/bench/compare_csv.py" "$work/ours.csv" "$work/theirs.csv"

t_long=$(best "$RUNS" "$bin" decode "$log" --dbc "$dbc" --layout long -o /dev/null)
t_ctd=$(best 1 sh -c "\"$PY\" -m cantools decode --single-line \"$dbc\" < \"$log\" > /dev/null")

# Codec only: frames already in memory (cantools on the first 200000 frames: per-frame cost).
codec_ours=$("$root/target/release/examples/dbc_codec_bench" "$dbc" "$log" "${sigs[@]}")
codec_py=$("$PY" "$root/bench/codec_cantools.py" "$dbc" "$log" 200000)

size=$(stat -c %s "$log")
"$PY" - "$N" "$size" "$t_ours" "$t_py" "$t_long" "$t_ctd" "$codec_ours" "$codec_py" <<'PYEOF'
import sys
n, size, ours, py, long_, ctd = (int(x) for x in sys.argv[1:7])
kv = lambda s: dict(p.split("=") for p in s.split())
co, cp = kv(sys.argv[7]), kv(sys.argv[8])
print(f"\ndecode throughput: {n} frames ({size / 1e6:.1f} MB candump log), 30-message DBC")
print(f"{'':44}{'time [s]':>10}{'frames/s':>14}{'ratio':>10}")
def row(name, ns, base):
    s = ns / 1e9
    print(f"{name:44}{s:>10.3f}{n / s:>14,.0f}{ns / base:>9.1f}x")
print("3 signals -> wide CSV")
row("  canekf decode", ours, ours)
row("  python-can + cantools + csv (script)", py, ours)
print("every signal (long CSV / cantools text)")
row("  canekf decode --layout long", long_, long_)
row("  cantools decode --single-line", ctd, long_)
print("codec only, frames in memory (every signal of each frame)")
a, b = float(co["all_ns_per_frame"]), float(cp["all_ns_per_frame"])
print(f"  {'canekf Database::decode_all':42}{a:>10.1f} ns/frame{'':>5}{1.0:>9.1f}x")
print(f"  {'cantools db.decode_message':42}{b:>10.1f} ns/frame{'':>5}{b / a:>9.1f}x")
print(f"  (canekf, the three chosen signals only: {float(co['three_ns_per_frame']):.1f} ns/frame incl. id lookup)")
print(f"\npython-can + cantools takes {py / ours:.0f}x as long as canekf for the same CSV.")
PYEOF
