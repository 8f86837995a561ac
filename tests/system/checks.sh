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

info "checks start: $(date -u +%H:%M:%S), sample log $(wc -l <"$DATA/sample.log") lines"
check_bus
check_version
echo "@@DONE"
