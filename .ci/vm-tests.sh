#!/usr/bin/env bash
# The tests that need a kernel device this machine lacks, in a VM: this machine's kernel has no
# vcan and no vivid, so boot Debian's kernel under qemu (software emulation, TCG) and inside it
# - create vcan0 and run the SocketCAN transport tests (hal/tests/lwa3_transport.rs with
#   SLP_VCAN=vcan0), then `slp can emulate` + `slp can bench --can vcan0`;
# - load vivid (the kernel's virtual video test driver) and run the V4L2 camera's conformance
#   suite on its capture node (tests/camera_conformance.rs built with --features v4l2,
#   SLP_V4L2_DEVICE=/dev/video0), and the perception node over it as `slp run --camera` runs it
#   (tests/camera_node.rs, v4l2::; over iceoryx2, so the VM mounts /dev/shm), then loop vivid's
#   HDMI output (/dev/video1) to its capture node and identify the boxes of a rendered frame
#   written to it (tests/vivid_loopback.rs, v4l2::).
#
# Installs only Debian packages (qemu-system-x86, busybox-static, cpio, and the kernel package
# that linux-image-amd64 depends on, downloaded by that exact name; the v4l2 build needs
# libclang, which .ci/run installs). Where the VM cannot be made or booted (no apt, no qemu, no
# kernel package), the step cannot run: in CI (`CI` set, as `.ci/run` sets it) that fails the
# script; run by hand elsewhere it prints SKIPPED and exits 77, never 0. Any test failure inside
# the VM, or fewer tests passing there than the test binaries list, fails this script.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never

skip() {
    if [ -n "${CI:-}" ]; then
        echo "== VM tests FAILED: they cannot run here: $*"
        exit 1
    fi
    echo "== VM tests SKIPPED (not in CI): $*"
    exit 77
}

WORK="${SLP_VM_WORK:-target/vm}"
mkdir -p "$WORK"
WORK="$(cd "$WORK" && pwd)"

echo "== VM: host packages"
need=()
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
dpkg -s busybox-static >/dev/null 2>&1 || need+=(busybox-static)
command -v cpio >/dev/null || need+=(cpio)
if [ "${#need[@]}" -gt 0 ]; then
    SUDO=""
    [ "$(id -u)" -ne 0 ] && SUDO="sudo -n"
    $SUDO apt-get update -qq >/dev/null 2>&1 || true
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null \
        || skip "cannot install ${need[*]} with apt-get"
fi
qemu-system-x86_64 --version >/dev/null 2>&1 || skip "qemu-system-x86_64 cannot run here"
BUSYBOX=/bin/busybox
[ -x "$BUSYBOX" ] || { echo "busybox-static installed no /bin/busybox"; exit 1; }

echo "== VM: kernel"
KPKG="$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/{print $2; exit}')"
[ -n "$KPKG" ] || skip "apt-cache cannot resolve the kernel package of linux-image-amd64"
# The modules the VM loads, in load order: CAN, then vivid after its dependencies.
CAN_MODULES="can-dev can can-raw vcan"
MEDIA_MODULES="mc videodev videobuf2-common videobuf2-v4l2 rc-core cec v4l2-dv-timings v4l2-tpg videobuf2-memops videobuf2-dma-contig videobuf2-vmalloc vivid"
# Cache only what the VM needs (the kernel and those modules), not the whole package.
KDIR="$WORK/kernel-$KPKG-media"
if [ ! -f "$KDIR/vmlinuz" ]; then
    (cd "$WORK" && rm -f "${KPKG}"_*.deb && apt-get download "$KPKG" >/dev/null) \
        || skip "cannot download $KPKG"
    rm -rf "$KDIR" "$WORK/extract"
    dpkg-deb -x "$WORK/${KPKG}"_*.deb "$WORK/extract"
    mkdir -p "$KDIR"
    for m in $CAN_MODULES $MEDIA_MODULES; do
        f="$(find "$WORK/extract/lib/modules" -name "$m.ko*" | head -n1)"
        [ -n "$f" ] || { echo "module $m not in $KPKG"; exit 1; }
        case "$f" in
            *.xz) xz -dc "$f" >"$KDIR/$m.ko" ;;
            *.zst) zstd -qdc "$f" >"$KDIR/$m.ko" ;;
            *) cp "$f" "$KDIR/$m.ko" ;;
        esac
    done
    cp "$(ls "$WORK"/extract/boot/vmlinuz-* | head -n1)" "$KDIR/vmlinuz"
    rm -rf "$WORK/extract" "$WORK/${KPKG}"_*.deb
fi
VMLINUZ="$KDIR/vmlinuz"

echo "== VM: test binaries"
# --workspace, not -p slp-hal: the workspace's feature set, so the test step's build is reused
# (with -p, cargo resolves hal's features alone and compiles it and its dependents again, 38 s).
TEST_BIN="$(cargo test --workspace --test lwa3_transport --no-run --message-format=json 2>/dev/null \
    | sed -n 's/.*"executable":"\([^"]*\)".*/\1/p' | tail -n1)"
[ -x "$TEST_BIN" ] || { echo "could not build the transport tests"; exit 1; }
# The V4L2 camera's conformance: the workspace's features plus slp's v4l2.
V4L2_BIN="$(cargo test --workspace --features slp/v4l2 --test camera_conformance --no-run --message-format=json 2>/dev/null \
    | sed -n 's/.*"executable":"\([^"]*\)".*/\1/p' | tail -n1)"
[ -x "$V4L2_BIN" ] || { echo "could not build the camera conformance tests with --features v4l2"; exit 1; }
NODE_BIN="$(cargo test --workspace --features slp/v4l2 --test camera_node --no-run --message-format=json 2>/dev/null \
    | sed -n 's/.*"executable":"\([^"]*\)".*/\1/p' | tail -n1)"
[ -x "$NODE_BIN" ] || { echo "could not build the camera node tests with --features v4l2"; exit 1; }
LOOP_BIN="$(cargo test --workspace --features slp/v4l2 --test vivid_loopback --no-run --message-format=json 2>/dev/null \
    | sed -n 's/.*"executable":"\([^"]*\)".*/\1/p' | tail -n1)"
[ -x "$LOOP_BIN" ] || { echo "could not build the vivid loopback tests with --features v4l2"; exit 1; }
# The tests the VM must pass: every test the binaries list under socketcan:: and v4l2::.
WANT_CAN="$("$TEST_BIN" --list --include-ignored socketcan:: 2>/dev/null | grep -c ': test$' || true)"
WANT_V4L2="$("$V4L2_BIN" --list --include-ignored v4l2:: 2>/dev/null | grep -c ': test$' || true)"
WANT_NODE="$("$NODE_BIN" --list --include-ignored v4l2:: 2>/dev/null | grep -c ': test$' || true)"
WANT_LOOP="$("$LOOP_BIN" --list --include-ignored v4l2:: 2>/dev/null | grep -c ': test$' || true)"
[ "$WANT_CAN" -gt 0 ] || { echo "the transport test binary lists no socketcan:: tests"; exit 1; }
[ "$WANT_V4L2" -gt 0 ] || { echo "the camera conformance binary lists no v4l2:: tests"; exit 1; }
[ "$WANT_NODE" -gt 0 ] || { echo "the camera node binary lists no v4l2:: tests"; exit 1; }
[ "$WANT_LOOP" -gt 0 ] || { echo "the vivid loopback binary lists no v4l2:: tests"; exit 1; }
WANT=$((WANT_CAN + WANT_V4L2 + WANT_NODE + WANT_LOOP))
# The slp binary serves the emulated modules and benchmarks the driver over vcan0.
cargo build -q --bin slp || { echo "could not build slp"; exit 1; }
SLP_BIN="$(pwd)/target/debug/slp"
"$SLP_BIN" can --help >/dev/null || { echo "slp has no working 'can' subcommand"; exit 1; }

echo "== VM: initramfs"
ROOT="$WORK/root"
rm -rf "$ROOT"
mkdir -p "$ROOT"/{bin,sbin,proc,sys,dev,tmp,mod,lib,lib64}
cp "$BUSYBOX" "$ROOT/bin/busybox"
for a in sh mount insmod echo cat poweroff sleep mkdir kill tr sed grep awk; do ln -sf busybox "$ROOT/bin/$a"; done
# iproute2's ip (busybox's cannot create vcan) with its shared libraries, and the binaries'.
cp /usr/sbin/ip "$ROOT/sbin/ip" 2>/dev/null || cp /sbin/ip "$ROOT/sbin/ip"
cp "$TEST_BIN" "$ROOT/bin/lwa3_transport"
cp "$V4L2_BIN" "$ROOT/bin/camera_conformance"
cp "$NODE_BIN" "$ROOT/bin/camera_node"
cp "$LOOP_BIN" "$ROOT/bin/vivid_loopback"
cp "$SLP_BIN" "$ROOT/bin/slp"
cp docs/lab/one-box.toml "$ROOT/one-box-lab.toml"
BINS=("$ROOT/bin/lwa3_transport" "$ROOT/bin/camera_conformance" "$ROOT/bin/camera_node" "$ROOT/bin/vivid_loopback" "$ROOT/bin/slp")
# Debug binaries carry hundreds of MB of debug info: the initramfs must fit the VM's memory.
for b in "${BINS[@]}"; do
    strip --strip-debug "$b" 2>/dev/null || true
done
for b in "$ROOT/sbin/ip" "${BINS[@]}"; do
    ldd "$b" | awk '$2 == "=>" {print $3; next} $1 ~ /^\// {print $1}' | while read -r lib; do
        [ -f "$lib" ] || continue
        mkdir -p "$ROOT$(dirname "$lib")"
        cp -L "$lib" "$ROOT$lib"
    done
done
cp "$KDIR"/*.ko "$ROOT/mod/"
cat >"$ROOT/init" <<'INIT'
#!/bin/sh
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev 2>/dev/null
# iceoryx2's shared memory (the perception node's test talks to it over iceoryx2).
mkdir -p /dev/shm && mount -t tmpfs shm /dev/shm
for m in MODULES; do insmod /mod/$m.ko || echo "insmod $m failed"; done
ip link add dev vcan0 type vcan && ip link set up vcan0 || echo "could not create vcan0"
echo "== in the VM: transport tests over vcan0"
# The socketcan cases run the same generic transport tests as the in-process ones (which the
# host runs in `cargo test`; under TCG their two polling threads only measure the emulator).
SLP_VCAN=vcan0 /bin/lwa3_transport --test-threads=1 --include-ignored socketcan::
rc=$?
if [ $rc -eq 0 ]; then
    echo "== in the VM: slp can emulate + slp can bench --can vcan0"
    # Long enough for the bench's three runs (0, 1 and 7 current reads per cycle); poweroff
    # ends it otherwise.
    /bin/slp can emulate --can vcan0 --seconds 300 --watchdog-ms 5000 &
    sleep 1
    # Emulated vCPUs shared by both processes: replies wait for the scheduler, so the ack and
    # watchdog timeouts are generous here (a functional check; the figures are not the hardware's).
    /bin/slp can bench --can vcan0 --cycles 500 --ack-timeout-us 200000 --currents 0,1,7
    rc=$?
    # The emulated modules leave the bus to the simulated lab below (two chains on one bus
    # answer every request twice).
    kill -TERM $! 2>/dev/null
    wait $! 2>/dev/null
fi
echo "== in the VM: the V4L2 camera's conformance on vivid's /dev/video0"
SLP_V4L2_DEVICE=/dev/video0 /bin/camera_conformance --test-threads=1 --include-ignored --nocapture v4l2::
v=$?
[ $rc -eq 0 ] && rc=$v
echo "== in the VM: the perception node over vivid's /dev/video0, as slp run --camera runs it"
SLP_V4L2_DEVICE=/dev/video0 /bin/camera_node --test-threads=1 --include-ignored --nocapture v4l2::
v=$?
[ $rc -eq 0 ] && rc=$v
echo "== in the VM: a rendered frame through vivid's output, looped to /dev/video0, identified"
for d in /sys/class/video4linux/*; do echo "$d: $(cat "$d/name")"; done
SLP_V4L2_DEVICE=/dev/video0 SLP_V4L2_OUTPUT=/dev/video1 /bin/vivid_loopback --test-threads=1 --include-ignored --nocapture v4l2::
v=$?
[ $rc -eq 0 ] && rc=$v
echo "== in the VM: the simulated lab and the arm's stack as two processes over vcan0"
# `slp sim serve` serves one-box's world behind the modules on vcan0; beside it the LWA3 driver
# pushes box 0 once through the control node (`slp run --scripted`, a lab's bring-up push).
# Software emulation steps the world far slower than real time, so both run on one slowed
# clock (LAB_SCALE times real time: the loop's 4 ms period is 80 ms here, room for a cycle's
# replies that each may wait for a physics step the emulated CPU makes slow; the driver waits
# 20 ms of that clock for each, 400 ms here); the lab's summary is the world's truth at the end.
# SLP_VM_MISSION=1 (set by hand, not in CI: the better part of an hour) runs the whole mission
# on one-box's lab file instead (`--camera sim-lab`). SLP_VM_LAB_SCALE=K (by hand) tries another
# K: at 0.1 the emulated CPU keeps up with the world only just (`docs/sim-lab-notes.md`).
LAB_SCALE="${SLP_VM_LAB_SCALE:-0.05}"
/bin/slp sim serve --can vcan0 --scenario one-box --time-scale $LAB_SCALE --fps 2 --watchdog-ms 1000 --json >/tmp/lab.json 2>/tmp/lab.log &
lab=$!
sleep 3
if [ "$SLP_VM_MISSION" = 1 ]; then
    /bin/slp run --backend lwa3 --can vcan0 --time-scale $LAB_SCALE --ack-timeout-us 20000 --no-rt --camera sim-lab --lab /one-box-lab.toml --no-report >/tmp/arm.json 2>/tmp/arm.log
else
    /bin/slp run --scripted --backend lwa3 --can vcan0 --time-scale $LAB_SCALE --ack-timeout-us 20000 --no-rt --scenario one-box --json >/tmp/arm.json 2>/tmp/arm.log
fi
m=$?
kill -TERM $lab
wait $lab
echo "the arm's stack exited $m; its log:"
cat /tmp/arm.log
echo "its report:"
cat /tmp/arm.json
echo "the lab's log and truth:"
cat /tmp/lab.log /tmp/lab.json
moved="$(tr -d ' \n' </tmp/lab.json | sed -n 's/.*"moved_m":\[\([0-9.e-]*\).*/\1/p')"
solved="$(grep -c '"success": true' /tmp/lab.json)"
echo "box 0 moved ${moved:-?} m in the lab's truth"
ok=0
if [ $m -eq 0 ]; then
    if [ "$SLP_VM_MISSION" = 1 ]; then
        [ "$solved" -ge 1 ] && ok=1
    else
        # The scripted push runs 5 cm past contact.
        awk -v d="${moved:-0}" 'BEGIN { exit !(d > 0.03) }' && ok=1
    fi
fi
if [ $ok -eq 1 ]; then
    echo "SLP_VM_LAB=ok"
else
    echo "SLP_VM_LAB=failed"
    [ $rc -eq 0 ] && rc=1
fi
echo "SLP_VM_RESULT=$rc"
poweroff -f
INIT
sed -i "s/MODULES/$CAN_MODULES $MEDIA_MODULES/" "$ROOT/init"
chmod +x "$ROOT/init"
(cd "$ROOT" && find . | cpio -o -H newc --quiet | gzip -1 >"$WORK/initrd.gz")

echo "== VM: booting $KPKG under qemu (tcg)"
LOG="$WORK/vm.log"
set +e
VM_TIMEOUT=900
[ "${SLP_VM_MISSION:-0}" = 1 ] && VM_TIMEOUT=3600
timeout $VM_TIMEOUT qemu-system-x86_64 -accel tcg -cpu max -m 2048 -smp 2 -nographic -no-reboot \
    -kernel "$VMLINUZ" -initrd "$WORK/initrd.gz" \
    -append "console=ttyS0 quiet panic=-1 rdinit=/init SLP_VM_MISSION=${SLP_VM_MISSION:-0} SLP_VM_LAB_SCALE=${SLP_VM_LAB_SCALE:-}" </dev/null 2>&1 | tee "$LOG" | grep -v '^\s*$'
qrc=${PIPESTATUS[0]}
set -e
res="$(sed -n 's/.*SLP_VM_RESULT=\([0-9]*\).*/\1/p' "$LOG" | tail -n1)"
if [ -z "$res" ]; then
    [ -s "$LOG" ] || skip "qemu exited ($qrc) without booting; see $LOG"
    echo "== VM tests: the VM did not report a result (qemu exit $qrc); see $LOG"
    exit 1
fi
[ "$res" = 0 ] || { echo "== VM tests FAILED inside the VM (exit $res)"; exit 1; }
grep -q 'SLP_VM_LAB=ok' "$LOG" || { echo "== VM tests FAILED: the simulated lab and the arm's stack as two processes over vcan0 (see $LOG)"; exit 1; }
got="$(awk '/^test result:/ {p += $4} END {print p + 0}' "$LOG")"
[ "$got" -ge "$WANT" ] || { echo "== VM tests FAILED: $got tests passed in the VM, $WANT listed ($WANT_CAN SocketCAN, $WANT_V4L2 V4L2, $WANT_NODE perception node, $WANT_LOOP vivid loopback)"; exit 1; }
echo "== VM tests passed inside the VM: $got ($WANT_CAN SocketCAN, $WANT_V4L2 V4L2, $WANT_NODE perception node, $WANT_LOOP vivid loopback)"
