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

cargo build --release --quiet --manifest-path "$root/Cargo.toml"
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

size=$(stat -c %s "$log")
"$PY" - "$N" "$size" "$t_ours" "$t_py" "$t_long" "$t_ctd" <<'PYEOF'
import sys
n, size, ours, py, long_, ctd = (int(x) for x in sys.argv[1:])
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
print(f"\npython-can + cantools takes {py / ours:.0f}x as long as canekf for the same CSV.")
PYEOF
