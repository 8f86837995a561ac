#!/usr/bin/env bash
# Decode throughput of `canekf decode` against the python-can + cantools script a user would
# write (bench/decode_cantools.py), measured in the same run on the same inputs:
# a 30-message DBC and an N-frame candump log (bench/gen_decode_bench.py), three chosen signals
# to a wide CSV. The same frames as Vector ASC and BLF (written by `canekf convert`) are decoded
# by both as well (python-can's ASCReader / BLFReader), and can-utils `log2asc` is timed on the
# candump log (it reads every line and writes ASC: the fastest peer that reads a candump log).
# Also times the long layout (every signal) against `cantools decode`, the closest cantools
# command (text output, not CSV). Checks that the CSVs agree (ASC/BLF: times as offsets from the
# first row, since python-can and canekf put the ASC time origin differently).
#
# FORMATS="asc blf" (default; "" for the candump log only) selects the extra formats.
#
# usage: bench/decode_throughput.sh            (N=1000000 frames, canekf best of RUNS=3)
#        N=200000 RUNS=5 bench/decode_throughput.sh
#        BIN=path/canekf BEFORE=other/canekf bench/decode_throughput.sh
#          (time a given binary instead of building; its examples/dbc_codec_bench next to it
#          is used when there, else the codec rows are left out. BEFORE also decodes every
#          input above, and the same frames as PEAK TRC, with another build in the same run:
#          each output must be byte-identical to this build's, and the CPU times of both are
#          printed, for a before/after ratio.)
# needs: cargo; CANEKF_PYTHON (or python3) with cantools and python-can.
set -euo pipefail

N=${N:-1000000}
RUNS=${RUNS:-3}
PY=${CANEKF_PYTHON:-python3}
root=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

[ -x /usr/bin/time ] || { echo "needs /usr/bin/time (apt-get install time)" >&2; exit 2; }
if [ -z "${BIN:-}" ]; then
    cargo build --release --quiet --manifest-path "$root/Cargo.toml" --bin canekf --example dbc_codec_bench
    BIN="$root/target/release/canekf"
fi
bin=$BIN
codec_bin="$(dirname "$bin")/examples/dbc_codec_bench"
"$PY" "$root/bench/gen_decode_bench.py" "$work" "$N"
dbc="$work/bench.dbc"
log="$work/bench.log"
sigs=(WheelSpeeds.WhlSpd_FL Brake.BrkPrs Accel.LongAcc)

# "WALL CPU" in ns: the best wall time and the best CPU time (user + system, GNU time) of RUNS
# runs of "$@". On a shared, loaded machine the wall time includes waiting for a core; the CPU
# time does not, so both are printed.
best() {
    local runs=$1 bw=0 bc=0 w c
    shift
    for ((i = 0; i < runs; i++)); do
        /usr/bin/time -f '%e %U %S' -o "$work/time" "$@"
        read -r w c < <(awk '{ printf "%.0f %.0f\n", $1 * 1e9, ($2 + $3) * 1e9 }' "$work/time")
        if ((bw == 0 || w < bw)); then bw=$w; fi
        if ((bc == 0 || c < bc)); then bc=$c; fi
    done
    echo "$bw $bc"
}

sig_args=()
for s in "${sigs[@]}"; do sig_args+=(--signal "$s"); done

# With BEFORE: `vs_before NAME FILE ARGS...` decodes FILE with this build and BEFORE (best of
# RUNS each, alternating), checks that the outputs are byte-identical, and notes both times.
vs_rows=()
vs_before() {
    [ -n "${BEFORE:-}" ] || return 0
    local name=$1 f=$2
    shift 2
    local a b
    a=$(best "$RUNS" "$bin" decode "$f" --dbc "$dbc" "$@" -o "$work/vs_after.csv" -q)
    b=$(best "$RUNS" "$BEFORE" decode "$f" --dbc "$dbc" "$@" -o "$work/vs_before.csv" -q)
    cmp "$work/vs_after.csv" "$work/vs_before.csv" || { echo "$name: this build and BEFORE differ" >&2; exit 1; }
    vs_rows+=("$name|$a|$b")
    rm -f "$work/vs_after.csv" "$work/vs_before.csv"
}

# One big file: --jobs 1 (one thread) and --jobs 2 (the log parsed by two worker threads,
# logfmt/parallel.rs); the outputs must be byte-identical.
t_one=$(best "$RUNS" "$bin" decode "$log" --dbc "$dbc" "${sig_args[@]}" -o "$work/ours1.csv" --jobs 1 -q)
t_ours=$(best "$RUNS" "$bin" decode "$log" --dbc "$dbc" "${sig_args[@]}" -o "$work/ours.csv" --jobs 2 -q)
cmp "$work/ours1.csv" "$work/ours.csv" || { echo "--jobs 1 and --jobs 2 outputs differ" >&2; exit 1; }
vs_before "candump, 3 signals, --jobs 2" "$log" "${sig_args[@]}" --jobs 2
vs_before "candump, 3 signals, --jobs 1" "$log" "${sig_args[@]}" --jobs 1
t_py=$(best 1 "$PY" "$root/bench/decode_cantools.py" "$log" "$dbc" "$work/theirs.csv" "${sigs[@]}")
"$PY" "$root/bench/compare_csv.py" "$work/ours.csv" "$work/theirs.csv"

t_l2a=$(best "$RUNS" log2asc -I "$log" -O /dev/null can0)

# The same frames as ASC and BLF.
# ASC is parsed on two threads too (--jobs 2, logfmt/parallel.rs): timed with --jobs 1 as well,
# and the outputs must be byte-identical.
declare -A T_OURS T_PY
t_asc_one="0 0"
for fmt in ${FORMATS:-asc blf}; do
    case $fmt in asc | blf) ;; *) continue ;; esac
    f="$work/bench.$fmt"
    "$bin" convert "$log" "$f"
    T_OURS[$fmt]=$(best "$RUNS" "$bin" decode "$f" --dbc "$dbc" "${sig_args[@]}" -o "$work/ours.$fmt.csv" --jobs 2 -q)
    if [ "$fmt" = asc ]; then
        t_asc_one=$(best "$RUNS" "$bin" decode "$f" --dbc "$dbc" "${sig_args[@]}" -o "$work/ours1.$fmt.csv" --jobs 1 -q)
        cmp "$work/ours1.$fmt.csv" "$work/ours.$fmt.csv" || { echo "ASC: --jobs 1 and --jobs 2 outputs differ" >&2; exit 1; }
        vs_before "ASC, 3 signals, --jobs 1" "$f" "${sig_args[@]}" --jobs 1
    fi
    vs_before "$fmt, 3 signals, --jobs 2" "$f" "${sig_args[@]}" --jobs 2
    T_PY[$fmt]=$(best 1 "$PY" "$root/bench/decode_cantools.py" "$f" "$dbc" "$work/theirs.$fmt.csv" "${sigs[@]}")
    printf '%s: ' "$fmt"
    "$PY" "$root/bench/compare_csv.py" --offsets "$work/ours.$fmt.csv" "$work/theirs.$fmt.csv"
    rm -f "$f"
done

t_long=$(best "$RUNS" "$bin" decode "$log" --dbc "$dbc" --layout long -o /dev/null -q)
vs_before "candump, --layout long" "$log" --layout long
if [ -n "${BEFORE:-}" ]; then
    # PEAK TRC (one thread; no peer timed here): the same frames, both builds.
    "$bin" convert "$log" "$work/bench.trc"
    vs_before "TRC, 3 signals" "$work/bench.trc" "${sig_args[@]}"
    rm -f "$work/bench.trc"
fi
t_ctd=$(best 1 sh -c "\"$PY\" -m cantools decode --single-line \"$dbc\" < \"$log\" > /dev/null")

# Codec only: frames already in memory (cantools on the first 200000 frames: per-frame cost).
codec_ours="all_ns_per_frame=0 three_ns_per_frame=0"
codec_py="all_ns_per_frame=0"
if [ -x "$codec_bin" ]; then
    codec_ours=$("$codec_bin" "$dbc" "$log" "${sigs[@]}")
    codec_py=$("$PY" "$root/bench/codec_cantools.py" "$dbc" "$log" 200000)
fi

size=$(stat -c %s "$log")
"$PY" - "$N" "$size" "$t_ours" "$t_py" "$t_long" "$t_ctd" "$codec_ours" "$codec_py" "$t_l2a" \
    "${T_OURS[asc]:-0 0}" "${T_PY[asc]:-0 0}" "${T_OURS[blf]:-0 0}" "${T_PY[blf]:-0 0}" "$t_one" "$t_asc_one" <<'PYEOF'
import sys
a = sys.argv[1:]
n, size = int(a[0]), int(a[1])
t = lambda s: tuple(int(x) for x in s.split())  # (wall ns, cpu ns)
ours, py, long_, ctd = t(a[2]), t(a[3]), t(a[4]), t(a[5])
kv = lambda s: dict(p.split("=") for p in s.split())
co, cp = kv(a[6]), kv(a[7])
l2a, asc_o, asc_p, blf_o, blf_p, one, asc_one = (t(x) for x in a[8:15])
print(f"\ndecode throughput: {n} frames ({size / 1e6:.1f} MB candump log), 30-message DBC")
print(f"{'':46}{'wall [s]':>9}{'frames/s':>13}{'ratio':>8}{'cpu [s]':>9}{'ratio':>8}")
def row(name, x, base):
    w, c = x[0] / 1e9, x[1] / 1e9
    print(f"{name:46}{w:>9.3f}{n / w:>13,.0f}{x[0] / base[0]:>7.1f}x{c:>9.3f}{x[1] / max(base[1], 1):>7.1f}x")
print("3 signals -> wide CSV (ratios: to canekf decode --jobs 2)")
row("  canekf decode --jobs 2 (two threads)", ours, ours)
row("  canekf decode --jobs 1 (one thread)", one, ours)
row("  python-can + cantools + csv (script)", py, ours)
row("  log2asc (can-utils, candump -> ASC)", l2a, ours)
if asc_o[0]:
    print("3 signals -> wide CSV, the same frames as Vector ASC")
    row("  canekf decode --jobs 2 (two threads)", asc_o, asc_o)
    row("  canekf decode --jobs 1 (one thread)", asc_one, asc_o)
    row("  python-can ASCReader + cantools (script)", asc_p, asc_o)
if blf_o[0]:
    print("3 signals -> wide CSV, the same frames as Vector BLF")
    row("  canekf decode", blf_o, blf_o)
    row("  python-can BLFReader + cantools (script)", blf_p, blf_o)
print("every signal (long CSV / cantools text)")
row("  canekf decode --layout long", long_, long_)
row("  cantools decode --single-line", ctd, long_)
x, y = float(co["all_ns_per_frame"]), float(cp["all_ns_per_frame"])
if x:
    print("codec only, frames in memory (every signal of each frame)")
    print(f"  {'canekf Database::decode_all':44}{x:>9.1f} ns/frame{'':>5}{1.0:>7.1f}x")
    print(f"  {'cantools db.decode_message':44}{y:>9.1f} ns/frame{'':>5}{y / x:>7.1f}x")
    print(f"  (canekf, the three chosen signals only: {float(co['three_ns_per_frame']):.1f} ns/frame incl. id lookup)")
r = lambda p, o, k: p[k] / max(o[k], 1)
print("\nratios (peer / canekf, same run; wall time, and CPU time in brackets):")
print(f"  candump: python-can + cantools {r(py, ours, 0):6.1f}x ({r(py, ours, 1):.1f}x)   --jobs 1: {r(py, one, 0):.1f}x ({r(py, one, 1):.1f}x)   (target >= 100x)")
if asc_o[0]:
    print(f"  ASC:     python-can + cantools {r(asc_p, asc_o, 0):6.1f}x ({r(asc_p, asc_o, 1):.1f}x)   --jobs 1: {r(asc_p, asc_one, 0):.1f}x ({r(asc_p, asc_one, 1):.1f}x)   (target >= 50x)")
if blf_o[0]:
    print(f"  BLF:     python-can + cantools {r(blf_p, blf_o, 0):6.1f}x ({r(blf_p, blf_o, 1):.1f}x)")
print(f"  candump: can-utils log2asc      {r(l2a, ours, 0):6.1f}x ({r(l2a, ours, 1):.1f}x)   --jobs 1: {r(l2a, one, 0):.1f}x ({r(l2a, one, 1):.1f}x)   (target >= 10x)")
print(f"  one big file on 2 cores: --jobs 1 / --jobs 2 wall {r(one, ours, 0):.2f}x")
PYEOF
if ((${#vs_rows[@]})); then
    echo
    echo "this build against BEFORE=$BEFORE (same inputs, outputs byte-identical; best of $RUNS; ratio = this build / BEFORE)"
    printf '%-34s%10s%10s%9s%10s%10s%9s\n' "" "wall [s]" "BEFORE" "ratio" "cpu [s]" "BEFORE" "ratio"
    for row in "${vs_rows[@]}"; do
        IFS='|' read -r name a b <<<"$row"
        read -r aw ac <<<"$a"
        read -r bw bc <<<"$b"
        awk -v n="$name" -v aw="$aw" -v ac="$ac" -v bw="$bw" -v bc="$bc" 'BEGIN {
            printf "%-34s%10.3f%10.3f%8.3fx%10.3f%10.3f%8.3fx\n", "  " n, aw / 1e9, bw / 1e9, aw / bw, ac / 1e9, bc / 1e9, ac / bc
        }'
    done
fi
