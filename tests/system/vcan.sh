#!/usr/bin/env bash
# Real-SocketCAN system test for canekf (monitor, replay) against can-utils on vcan0.
#
# Where the checks run:
#   * on this host, when it has vcan (`ip link add dev vcan0 type vcan` works);
#   * otherwise inside a throw-away VM: Debian's kernel booted with qemu (TCG is fine) from an
#     initramfs that holds busybox, the can/can-raw/can-dev/vcan modules, can-utils, iproute2's
#     `ip`, canekf and the shared libraries of all of them. The checks (tests/system/checks.sh)
#     report over the serial console with `@@` markers which this script parses.
#
# Usage: tests/system/vcan.sh [--host|--vm] [--release] [--keep]
#   --host / --vm   force where the checks run (default: host when it has vcan, else VM)
#   --release       build and test the release binary (default: the dev profile)
#   --keep          keep the work directory (tests/system/work) for inspection
# Environment: CANEKF_BIN (use this binary, no build), CANEKF_VM_TIMEOUT (seconds, default 300),
#   CANEKF_VM_KVM=1 (use KVM instead of TCG),
#   CANEKF_SAMPLE_LOG (log to replay; default: sample_logs/*.log, else one made by `canekf simulate`
#   or, before simulate exists, a synthetic log).
# Exit status: 0 when every check passed, 1 when one failed, 2 when the harness itself failed.
set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
WORK=$HERE/work
MODE=auto
PROFILE=dev
KEEP=0
for a in "$@"; do
    case $a in
        --host) MODE=host ;;
        --vm) MODE=vm ;;
        --release) PROFILE=release ;;
        --keep) KEEP=1 ;;
        -h | --help) sed -n '2,20p' "$0"; exit 0 ;;
        *) echo "vcan.sh: unknown argument $a" >&2; exit 2 ;;
    esac
done

log() { echo "vcan.sh: $*" >&2; }
die() { log "error: $*"; exit 2; }

# ---------------------------------------------------------------- packages
apt_install() {
    # Install Debian packages, waiting for another apt/dpkg to release its lock.
    local tries=0
    export DEBIAN_FRONTEND=noninteractive
    while true; do
        if apt-get install -y --no-install-recommends "$@" >"$WORK/apt.log" 2>&1; then
            return 0
        fi
        if grep -q 'Could not get lock\|Unable to acquire the dpkg' "$WORK/apt.log" && [ $tries -lt 60 ]; then
            tries=$((tries + 1)); sleep 5; continue
        fi
        if grep -q 'Unable to locate package\|has no installation candidate' "$WORK/apt.log" && [ ! -e "$WORK/.apt-updated" ]; then
            apt-get update >>"$WORK/apt.log" 2>&1 || true
            touch "$WORK/.apt-updated"; continue
        fi
        cat "$WORK/apt.log" >&2
        die "apt-get install $* failed"
    done
}

need_pkgs() {
    # need_pkgs "cmd-or-path:package" ...
    local missing=() spec
    for spec in "$@"; do
        local what=${spec%%:*} pkg=${spec#*:}
        if [[ $what == /* ]]; then
            compgen -G "$what" >/dev/null || missing+=("$pkg")
        else
            command -v "$what" >/dev/null || missing+=("$pkg")
        fi
    done
    if [ ${#missing[@]} -gt 0 ]; then
        [ "$(id -u)" = 0 ] || die "missing packages: ${missing[*]} (run as root or install them)"
        log "installing ${missing[*]}"
        apt_install "${missing[@]}"
    fi
}

rm -rf "$WORK"
mkdir -p "$WORK"
cleanup() { [ $KEEP = 1 ] || rm -rf "$WORK"; }
trap cleanup EXIT

need_pkgs candump:can-utils cansend:can-utils canplayer:can-utils cangen:can-utils ip:iproute2

# ---------------------------------------------------------------- our binary
if [ -n "${CANEKF_BIN:-}" ]; then
    BIN=$(readlink -f "$CANEKF_BIN")
else
    if [ $PROFILE = release ]; then
        (cd "$ROOT" && cargo build --release --bin canekf --quiet) || die "cargo build failed"
        BIN=$ROOT/target/release/canekf
    else
        (cd "$ROOT" && cargo build --bin canekf --quiet) || die "cargo build failed"
        BIN=$ROOT/target/debug/canekf
    fi
fi
[ -x "$BIN" ] || die "no canekf binary at $BIN"

# ---------------------------------------------------------------- test data
DATA=$WORK/data
mkdir -p "$DATA"
cp "$HERE/checks.sh" "$DATA/checks.sh"
SAMPLE=${CANEKF_SAMPLE_LOG:-}
if [ -z "$SAMPLE" ]; then
    SAMPLE=$(ls "$ROOT"/sample_logs/*.log 2>/dev/null | head -1 || true)
fi
if [ -n "$SAMPLE" ]; then
    cp "$SAMPLE" "$DATA/sample.log"
elif ! "$BIN" simulate --surface dry-asphalt --seed 1 --duration 20 -o "$DATA/sample.log" 2>/dev/null; then
    die "no sample log: none in sample_logs/ and canekf simulate failed"
fi
[ -d "$ROOT/dbc" ] && cp -r "$ROOT/dbc" "$DATA/dbc"

IFACE=vcan0

# ---------------------------------------------------------------- host mode
host_has_vcan() {
    [ "$(id -u)" = 0 ] || return 1
    modprobe vcan 2>/dev/null || true
    if ip link show dev $IFACE >/dev/null 2>&1; then
        log "$IFACE already exists on this host; not touching it"
        return 1
    fi
    ip link add dev $IFACE type vcan 2>/dev/null || return 1
    ip link del dev $IFACE
}

summarize() {
    # Parse the @@ markers in $1; print them; return 0 if all passed and the run completed.
    local out=$1
    tr -d '\r' <"$out" | grep '^@@' >"$WORK/markers" || true
    sed 's/^@@//' "$WORK/markers"
    local fails passes
    fails=$(grep -c '^@@CHECK [^ ]* FAIL' "$WORK/markers" || true)
    passes=$(grep -c '^@@CHECK [^ ]* PASS' "$WORK/markers" || true)
    echo "vcan: $passes passed, $fails failed"
    if ! grep -q '^@@DONE' "$WORK/markers"; then
        log "the checks did not finish (no @@DONE marker); console output follows"
        tail -n 60 "$out" >&2
        return 1
    fi
    [ "$fails" = 0 ] && [ "$passes" -gt 0 ]
}

if [ $MODE = host ] || { [ $MODE = auto ] && host_has_vcan; }; then
    log "running the checks on this host ($(uname -r))"
    ip link add dev $IFACE type vcan || die "cannot create $IFACE here"
    ip link set $IFACE mtu 72 up
    trap 'ip link del dev $IFACE 2>/dev/null || true; cleanup' EXIT
    set +e
    (cd "$WORK" && CANEKF="$BIN" IFACE=$IFACE IP=ip DATA="$DATA" OUT="$WORK/out" \
        bash "$DATA/checks.sh") 2>&1 | tee "$WORK/console.log"
    set -e
    summarize "$WORK/console.log" && exit 0 || exit 1
fi

# ---------------------------------------------------------------- VM mode
need_pkgs qemu-system-x86_64:qemu-system-x86 '/boot/vmlinuz-*:linux-image-amd64' \
    cpio:cpio xz:xz-utils
if ! [ -x /bin/busybox ] || ldd /bin/busybox >/dev/null 2>&1; then
    need_pkgs /nonexistent-busybox-static:busybox-static
fi
ldd /bin/busybox >/dev/null 2>&1 && die "/bin/busybox is not the static build (install busybox-static)"

# The newest installed kernel that ships vcan.
KVER=
for k in $(ls -v /boot/vmlinuz-* 2>/dev/null | tac); do
    v=${k#/boot/vmlinuz-}
    if compgen -G "/lib/modules/$v/kernel/drivers/net/can/vcan.ko*" >/dev/null; then KVER=$v; break; fi
done
[ -n "$KVER" ] || die "no kernel in /boot with a vcan module (install linux-image-amd64)"
MODDIR=/lib/modules/$KVER

# Decompress the kernel once (cached): booting the uncompressed ELF (PVH entry) skips the
# in-guest decompression, which costs seconds under TCG.
CACHE=${XDG_CACHE_HOME:-$HOME/.cache}/canekf-vm
mkdir -p "$CACHE"
KERNEL=/boot/vmlinuz-$KVER
VMLINUX=$CACHE/vmlinux-$KVER
if [ ! -s "$VMLINUX" ] && command -v readelf >/dev/null; then
    off=$(LC_ALL=C grep -obUaP '\xfd7zXZ\x00' "$KERNEL" | head -1 | cut -d: -f1 || true)
    if [ -n "$off" ]; then
        tail -c +$((off + 1)) "$KERNEL" | xz -dc >"$VMLINUX.tmp" 2>/dev/null || true
        # Booting an ELF vmlinux needs the Xen PVH entry note (type 0x12).
        if readelf -n "$VMLINUX.tmp" 2>/dev/null | grep -q '(0x00000012)'; then
            mv "$VMLINUX.tmp" "$VMLINUX"
        fi
        rm -f "$VMLINUX.tmp"
    fi
fi
[ -s "$VMLINUX" ] && KERNEL=$VMLINUX

# --- initramfs
R=$WORK/root
mkdir -p "$R"/{bin,sbin,lib,lib64,usr/bin,proc,sys,dev,tmp,run,mod,opt/iproute2,data,out}
cp /bin/busybox "$R/bin/busybox"

copy_with_libs() {
    # copy_with_libs SRC DEST-IN-ROOT: the binary plus every shared library ldd resolves.
    local src=$1 dst=$2 lib
    mkdir -p "$(dirname "$R/$dst")"
    cp -L "$src" "$R/$dst"
    for lib in $(ldd "$src" 2>/dev/null | grep -o '/[^ ]*' || true); do
        [ -e "$R/$lib" ] && continue
        mkdir -p "$(dirname "$R/$lib")"
        cp -L "$lib" "$R/$lib"
    done
}
for t in candump cansend canplayer cangen; do copy_with_libs "$(command -v $t)" /usr/bin/$t; done
copy_with_libs "$(command -v ip)" /opt/iproute2/ip
# Our binary without its debug info (a smaller initramfs boots faster).
strip -o "$WORK/canekf" "$BIN" 2>/dev/null || cp "$BIN" "$WORK/canekf"
copy_with_libs "$WORK/canekf" /usr/bin/canekf

# Modules in dependency order (dependencies first), from modules.dep.
MODS=()
add_mod() {
    local rel=$1 dep
    for m in "${MODS[@]:-}"; do [ "$m" = "$rel" ] && return 0; done
    for dep in $(awk -v m="$rel" -F': *' '$1 == m { print $2 }' "$MODDIR/modules.dep"); do
        add_mod "$dep"
    done
    MODS+=("$rel")
}
for name in can can-raw can-dev vcan; do
    rel=$(awk -F: -v n="$name" '{ f = $1; sub(/.*\//, "", f); sub(/\.ko.*/, "", f); if (f == n) { print $1; exit } }' "$MODDIR/modules.dep")
    [ -n "$rel" ] || die "module $name not in $MODDIR/modules.dep"
    add_mod "$rel"
done
: >"$R/mod/order"
i=0
for rel in "${MODS[@]}"; do
    i=$((i + 1))
    f=$(printf '%02d-%s.ko' $i "$(basename "${rel%%.ko*}")")
    case $rel in
        *.ko.xz) xz -dc "$MODDIR/$rel" >"$R/mod/$f" ;;
        *.ko.zst) zstd -dcq "$MODDIR/$rel" >"$R/mod/$f" ;;
        *.ko.gz) gzip -dc "$MODDIR/$rel" >"$R/mod/$f" ;;
        *) cp "$MODDIR/$rel" "$R/mod/$f" ;;
    esac
    echo "$f" >>"$R/mod/order"
done
cp -r "$DATA"/. "$R/data/"

cat >"$R/init" <<'EOF'
#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/usr/bin:/bin:/sbin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev 2>/dev/null
mount -t tmpfs tmp /tmp
for m in $(cat /mod/order); do
    insmod /mod/$m || echo "@@CHECK boot FAIL insmod $m"
done
IP=/opt/iproute2/ip
$IP link set lo up
if $IP link add dev vcan0 type vcan && $IP link set vcan0 mtu 72 up; then
    echo "@@INFO kernel $(uname -r), $(nproc) vCPU"
    cd /tmp && CANEKF_DEBUG=@DEBUG@ CANEKF=/usr/bin/canekf IFACE=vcan0 IP=$IP DATA=/data OUT=/out sh /data/checks.sh
else
    echo "@@CHECK boot FAIL cannot create vcan0"
    echo "@@DONE"
fi
sync
poweroff -f
echo o >/proc/sysrq-trigger
EOF
sed -i "s/@DEBUG@/${CANEKF_DEBUG:-}/" "$R/init"
chmod +x "$R/init"
(cd "$R" && find . -print0 | cpio --null -o -H newc --quiet) >"$WORK/initramfs.cpio"

# TCG by default: a /dev/kvm can be present yet unusable (nested virtualisation that fails
# on the guest's first cmpxchg16b); CANEKF_VM_KVM=1 opts in.
ACCEL=(-accel tcg)
[ "${CANEKF_VM_KVM:-0}" = 1 ] && ACCEL=(-accel kvm)
[ -n "${CANEKF_VM_ICOUNT:-}" ] && ACCEL+=(-icount "$CANEKF_VM_ICOUNT")
# The timing checks measure scheduling in the guest: as root, give the VM priority over
# builds running beside it (a 1-vCPU TCG guest stalls whenever the host preempts it).
NICE=
[ "$(id -u)" = 0 ] && NICE="nice -n -10"
log "host load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
log "booting $KVER in qemu ($(basename "$KERNEL"), initramfs $(du -h "$WORK/initramfs.cpio" | cut -f1))"
set +e
timeout "${CANEKF_VM_TIMEOUT:-300}" $NICE qemu-system-x86_64 "${ACCEL[@]}" -m 512 -smp 1 -nographic -no-reboot \
    -nic none -kernel "$KERNEL" -initrd "$WORK/initramfs.cpio" \
    -append 'console=ttyS0 quiet panic=-1' </dev/null >"$WORK/console.log" 2>&1
rc=$?
set -e
log "host load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
[ $rc = 124 ] && log "the VM timed out after ${CANEKF_VM_TIMEOUT:-300} s"
summarize "$WORK/console.log" && exit 0 || exit 1
