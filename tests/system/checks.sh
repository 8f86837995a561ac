#!/bin/sh
# The checks of the vcan system test. POSIX sh: runs under busybox sh inside the VM and under
# bash/dash on a host with vcan. Started by tests/system/vcan.sh with:
#   CANEKF  path of the canekf binary      IFACE  the vcan interface (up, MTU 72)
#   IP      iproute2's ip (full path: busybox's own applets shadow PATH in the VM)
#   DATA    directory with sample.log (+ dbc/)   OUT  scratch directory for outputs
# Reports one line per result, parsed by vcan.sh:
#   @@CHECK <name> PASS|FAIL <detail>     @@FIGURE <name> <value>     @@INFO <text>     @@DONE
set -u
: "${CANEKF:?}" "${IFACE:?}" "${IP:?}" "${DATA:?}" "${OUT:?}"
mkdir -p "$OUT"
T=$OUT

pass() { echo "@@CHECK $1 PASS ${2:-}"; }
fail() { echo "@@CHECK $1 FAIL ${2:-}"; }
figure() { echo "@@FIGURE $1 $2"; }
info() { echo "@@INFO $*"; }

# ------------------------------------------------------------------ 0. the bus and the binary
check_bus() {
    candump -L "$IFACE" >"$T/bus.log" 2>"$T/bus.err" &
    dump=$!
    sleep 0.3
    cansend "$IFACE" 123#DEADBEEF
    cansend "$IFACE" 12345678#0011
    cansend "$IFACE" 456##1AABBCCDD
    sleep 0.3
    kill "$dump"
    wait "$dump" 2>/dev/null
    got=$(sed 's/^([0-9.]*) //' "$T/bus.log" | tr '\n' ' ')
    # can-utils before 2025.01 writes FD flags without FDF (##1), later ones with it (##5).
    case $got in
        "$IFACE 123#DEADBEEF $IFACE 12345678#0011 $IFACE 456##1AABBCCDD "* | \
            "$IFACE 123#DEADBEEF $IFACE 12345678#0011 $IFACE 456##5AABBCCDD "*)
            pass bus "candump saw the 3 cansend frames" ;;
        *) fail bus "candump -L saw: '$got' $(cat "$T/bus.err")" ;;
    esac
}

check_version() {
    if v=$("$CANEKF" --version 2>&1); then
        case $v in
            canekf\ *) pass version "$v" ;;
            *) fail version "unexpected --version output: $v" ;;
        esac
    else
        fail version "canekf --version failed: $v"
    fi
}

# Frame tokens of a candump log, FD flags reduced to BRS/ESI (can-utils >= 2025.01 adds FDF).
frames_of() {
    awk '{ f = $3; i = index(f, "##");
           if (i > 0) { c = substr(f, i + 2, 1); v = index("0123456789ABCDEF", toupper(c)) - 1;
                        f = substr(f, 1, i + 1) (v % 4) substr(f, i + 3) }
           print f }' "$1"
}

# Inter-frame timing error of a capture against its source log, in µs:
# |(rx[i] - rx[i-1]) - (log[i] - log[i-1])|; prints "median p99 max n".
timing_error() {
    awk '{ ts = substr($1, 2, length($1) - 2); split(ts, p, ".");
           if (NR == 1) base = p[1]; print (p[1] - base) * 1000000 + (("1" substr(p[2], 1, 6)) - 1000000) }' "$1" >"$T/t_log"
    awk '{ ts = substr($1, 2, length($1) - 2); split(ts, p, ".");
           if (NR == 1) base = p[1]; print (p[1] - base) * 1000000 + (("1" substr(p[2], 1, 6)) - 1000000) }' "$2" >"$T/t_rx"
    paste "$T/t_log" "$T/t_rx" | awk 'NR > 1 { d = ($2 - prx) - ($1 - plog); if (d < 0) d = -d; print d }
        { plog = $1; prx = $2 }' | sort -n >"$T/t_err"
    n=$(wc -l <"$T/t_err")
    if [ "$n" -lt 2 ]; then echo "0 0 0 $n"; return; fi
    med=$(sed -n "$(( (n + 1) / 2 ))p" "$T/t_err")
    p99=$(sed -n "$(( (n * 99 + 99) / 100 ))p" "$T/t_err")
    max=$(tail -n 1 "$T/t_err")
    echo "$med $p99 $max $n"
}

# Start candump -L on the bus into $1; sets $dump to its pid.
start_dump() {
    candump -L "$IFACE" >"$1" 2>"$1.err" &
    dump=$!
    sleep 0.3
}
stop_dump() {
    sleep 0.3
    kill "$dump" 2>/dev/null
    wait "$dump" 2>/dev/null
}

# Median of the numbers given as arguments.
median_of() {
    printf '%s\n' "$@" | sort -n | sed -n "$(( ($# + 1) / 2 ))p"
}

# ------------------------------------------------------------------ 2. replay vs canplayer
check_replay() {
    log=$DATA/sample.log
    logif=$(awk '/^\(/ { print $2; exit }' "$log")
    n=$(grep -c '^(' "$log")
    frames_of "$log" >"$T/want.frames"

    start_dump "$T/replay.cap"
    "$CANEKF" replay "$log" --map "$logif=$IFACE" -q 2>"$T/replay.err"
    rc=$?
    stop_dump
    if [ $rc != 0 ]; then
        fail replay "canekf replay exited $rc: $(head -c 300 "$T/replay.err")"
        return
    fi
    frames_of "$T/replay.cap" >"$T/got.frames"
    got=$(wc -l <"$T/got.frames")
    if cmp -s "$T/want.frames" "$T/got.frames"; then
        pass replay "candump saw all $n frames, same ids/flags/data/order"
    else
        fail replay "candump saw $got of $n frames; first difference: $(diff "$T/want.frames" "$T/got.frames" | sed -n 2,3p | tr '\n' ' ')"
    fi

    # Timing: the first 1000 frames, canekf and canplayer in turn, 5 rounds each (the
    # figures are the medians over the rounds: a TCG guest on a busy host has stalls).
    grep '^(' "$log" | head -n 1000 >"$T/timing.log"
    m=$(wc -l <"$T/timing.log")
    ours_meds="" ours_p99s="" cp_meds="" cp_p99s=""
    for round in 1 2 3 4 5; do
        start_dump "$T/t-ours.cap"
        "$CANEKF" replay "$T/timing.log" --map "$logif=$IFACE" -q
        stop_dump
        set -- $(timing_error "$T/timing.log" "$T/t-ours.cap")
        ours_meds="$ours_meds $1" ours_p99s="$ours_p99s $2"
        start_dump "$T/t-cp.cap"
        canplayer -I "$T/timing.log" "$IFACE=$logif"
        stop_dump
        set -- $(timing_error "$T/timing.log" "$T/t-cp.cap")
        cp_meds="$cp_meds $1" cp_p99s="$cp_p99s $2"
    done
    start_dump "$T/t-g0.cap"
    canplayer -g 0 -I "$T/timing.log" "$IFACE=$logif"
    stop_dump
    set -- $(timing_error "$T/timing.log" "$T/t-g0.cap")
    g0_med=$1 g0_p99=$2
    [ -n "${CANEKF_DEBUG:-}" ] && info "DEBUG g0 deciles $(awk '{ a[NR] = $1 } END { for (q = 1; q <= 10; q++) printf "%d ", a[int(NR * q / 10)] }' "$T/t_err") first: $(paste "$T/t_log" "$T/t_rx" | sed -n 1,12p | tr '\n\t' ' :')"
    ours_med=$(median_of $ours_meds) ours_p99=$(median_of $ours_p99s)
    cp_med=$(median_of $cp_meds) cp_p99=$(median_of $cp_p99s)
    figure replay_timing_error_us "canekf median $ours_med p99 $ours_p99 | canplayer median $cp_med p99 $cp_p99 | canplayer -g 0 median $g0_med p99 $g0_p99 (inter-frame error, $m frames, medians of 5 rounds; per round canekf med/p99:$ours_meds /$ours_p99s canplayer:$cp_meds /$cp_p99s)"
    if [ "$ours_med" -le "$cp_med" ] && [ "$ours_p99" -le "$cp_p99" ]; then
        pass replay_timing "canekf median $ours_med µs p99 $ours_p99 µs <= canplayer median $cp_med µs p99 $cp_p99 µs"
    else
        fail replay_timing "canekf median $ours_med µs p99 $ours_p99 µs vs canplayer median $cp_med µs p99 $cp_p99 µs"
    fi
}

info "checks start: $(date -u +%H:%M:%S), sample log $(wc -l <"$DATA/sample.log") lines, clocksource $(cat /sys/devices/system/clocksource/clocksource0/current_clocksource 2>/dev/null)"
check_bus
check_version
check_replay
echo "@@DONE"
