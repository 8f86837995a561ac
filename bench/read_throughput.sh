#!/usr/bin/env bash
# Read throughput of `canekf info` on a 1,000,000-frame candump log and its ASC twin, against
# can-utils log2asc / asc2log and python-can's LogReader on the same files, in the same run.
# Prints wall time, frames/s, MB/s and peak RSS (from /usr/bin/time -v) for each, and ratios.
#
# Usage: bench/read_throughput.sh [FRAMES]     (env: CANEKF_PYTHON = python with python-can)
set -euo pipefail
cd "$(dirname "$0")/.."
N=${1:-1000000}
PY=${CANEKF_PYTHON:-.venv/bin/python}
WORK=${BENCH_DIR:-target/bench}
mkdir -p "$WORK"
[ -x /usr/bin/time ] || { echo "needs /usr/bin/time (apt-get install time)" >&2; exit 2; }

cargo build --release --quiet
BIN=target/release/canekf
LOG=$WORK/bench-$N.log
ASC=$WORK/bench-$N.asc
if [ ! -s "$LOG" ]; then
    python3 bench/gen_candump.py "$N" > "$LOG"
fi
if [ ! -s "$ASC" ]; then
    "$BIN" convert "$LOG" "$ASC"
fi

# run NAME FILE CMD... : time one reader, print a row, remember the wall time.
declare -A WALL CPU
row() { printf '%-28s %-4s %8s %8s %12s %9s %10s\n' "$@"; }
run() {
    local name=$1 file=$2; shift 2
    local tf; tf=$(mktemp)
    /usr/bin/time -v -o "$tf" "$@" > /dev/null
    local wall rss bytes cpu
    wall=$(awk -F': ' '/Elapsed \(wall clock\)/ {n=split($2,a,":"); s=0; for(i=1;i<=n;i++) s=s*60+a[i]; print s}' "$tf")
    rss=$(awk -F': ' '/Maximum resident set size/ {print $2}' "$tf")
    cpu=$(awk -F': ' '/User time|System time/ {s+=$2} END {printf "%.2f", s}' "$tf")
    rm -f "$tf"
    bytes=$(stat -c %s "$file")
    WALL[$name]=$wall
    CPU[$name]=$cpu
    row "$name" "${file##*.}" "$wall" "$cpu" \
        "$(awk -v n="$N" -v w="$wall" 'BEGIN{printf "%.0f", n/w}')" \
        "$(awk -v b="$bytes" -v w="$wall" 'BEGIN{printf "%.1f", b/w/1e6}')" \
        "$(awk -v k="$rss" 'BEGIN{printf "%.1f", k/1024}')"
}

echo "frames: $N   candump: $(du -h "$LOG" | cut -f1)   asc: $(du -h "$ASC" | cut -f1)"
row reader fmt "wall s" "cpu s" "frames/s" "MB/s" "peak MiB"
run "canekf info" "$LOG" "$BIN" info "$LOG"
run "log2asc (can-utils)" "$LOG" log2asc -I "$LOG" -O /dev/null can0 can1
if [ -x "$PY" ] || command -v "$PY" > /dev/null; then
    run "python-can LogReader" "$LOG" "$PY" bench/pycan_read.py "$LOG"
fi
run "canekf info (asc)" "$ASC" "$BIN" info "$ASC"
run "asc2log (can-utils)" "$ASC" asc2log -I "$ASC" -O /dev/null 2> /dev/null
if [ -x "$PY" ] || command -v "$PY" > /dev/null; then
    run "python-can LogReader (asc)" "$ASC" "$PY" bench/pycan_read.py "$ASC"
fi

ratio() {
    awk -v a="${WALL[$1]:-0}" -v b="${WALL[$2]:-0}" -v c="${CPU[$1]:-0}" -v d="${CPU[$2]:-0}" -v l="$3" \
        'BEGIN{ if (a>0 && b>0 && c>0) printf "%-36s %7.2fx wall %7.2fx cpu\n", l, b/a, d/c }'
}
echo
echo "speed-up of canekf (peer time / canekf time; frames/s and MB/s above are from wall time):"
ratio "canekf info" "log2asc (can-utils)" "candump: vs log2asc"
ratio "canekf info" "python-can LogReader" "candump: vs python-can LogReader"
ratio "canekf info (asc)" "asc2log (can-utils)" "asc: vs asc2log"
ratio "canekf info (asc)" "python-can LogReader (asc)" "asc: vs python-can LogReader"
