#!/usr/bin/env bash
# The SocketCAN test: boots Debian's kernel under qemu (software emulation, no KVM
# needed) with an initramfs holding busybox, the can/can-raw/can-dev/vcan modules,
# can-utils and the project's binaries (the dev profile `cargo test` has built: its
# dependencies are optimised, and no second build of everything is needed); the VM creates vcan0 (classical) and
# vcan1 (CAN FD, mtu 72), runs the checks of tests/microvm/checks.sh and powers off.
#
#   tests/microvm/run.sh              # build, boot, check; exit 0 only if every check passed
#   tests/microvm/run.sh --no-build   # use the binaries already in target/debug
#   tests/microvm/run.sh --keep       # keep the staged initramfs tree (target/microvm/root)
#
# Environment: HIL_MICROVM_WORK (staging directory, default target/microvm: give two
# concurrent runs different ones), HIL_MICROVM_TIMEOUT (s, default 300: the VM is killed after it),
# HIL_MICROVM_MEM (MiB, default 1024), HIL_MICROVM_MACHINE (default q35),
# HIL_MICROVM_ACCEL (default tcg; kvm where it works), HIL_MICROVM_KERNEL (a
# /boot/vmlinuz-* to use; default the newest).
#
# Everything comes from Debian packages (qemu-system-x86, linux-image-amd64,
# busybox-static, can-utils; iproute2 for `ip link add ... type vcan`), installed with
# apt-get when missing. Output: the VM's console, whose check lines are
# `PASS name` / `FAIL name: reason` / `INFO ...`, and one closing line
# `N passed, N failed`. Exit status: 0 all passed; 1 a check failed, or the closing line
# is missing (the VM crashed or timed out); 2 bad arguments or setup failure.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
cd "$root"

build=1
keep=0
for a in "$@"; do
  case "$a" in
    --no-build) build=0 ;;
    --keep) keep=1 ;;
    -h | --help)
      sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'
      exit 0
      ;;
    *)
      echo "run.sh: unknown argument '$a' (see --help)" >&2
      exit 2
      ;;
  esac
done

timeout_s=${HIL_MICROVM_TIMEOUT:-300}
mem=${HIL_MICROVM_MEM:-1024}
work=${HIL_MICROVM_WORK:-$root/target/microvm}
t_start=$(date +%s)

say() { printf 'microvm: %s\n' "$*" >&2; }
die() {
  say "error: $*"
  exit 2
}

# --- 1. Debian packages, only when missing ------------------------------------------
# package -> a file it provides that we use
declare -A provides=(
  [qemu-system-x86]=/usr/bin/qemu-system-x86_64
  [busybox-static]=/bin/busybox
  [can-utils]=/usr/bin/candump
  [iproute2]=/usr/sbin/ip
)
need=()
for p in "${!provides[@]}"; do
  [ -e "${provides[$p]}" ] || need+=("$p")
done
compgen -G '/boot/vmlinuz-*' >/dev/null || need+=(linux-image-amd64)
# busybox (dynamic) also provides /bin/busybox: insist on the static one.
if [ -e /bin/busybox ] && ldd /bin/busybox >/dev/null 2>&1; then need+=(busybox-static); fi
if [ ${#need[@]} -gt 0 ]; then
  say "installing Debian packages: ${need[*]}"
  sudo_=""
  [ "$(id -u)" -eq 0 ] || sudo_=sudo
  $sudo_ apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_ apt-get install -y -qq --no-install-recommends "${need[@]}" \
    || die "apt-get install ${need[*]} failed"
fi

# --- 2. kernel and modules ------------------------------------------------------------
kernel=${HIL_MICROVM_KERNEL:-$(ls -1 /boot/vmlinuz-* 2>/dev/null | sort -V | tail -1)}
[ -r "$kernel" ] || die "no readable kernel (/boot/vmlinuz-*): install linux-image-amd64${kernel:+ ($kernel is not readable: run as root)}"
kver=${kernel#/boot/vmlinuz-}
moddir=/lib/modules/$kver
[ -d "$moddir" ] || die "kernel $kernel has no modules in $moddir"

# The modules to load, dependencies first (modinfo's `depends`), each once.
declare -a load_order=()
declare -A seen=()
add_module() {
  local m=$1 d
  [ -n "${seen[$m]:-}" ] && return 0
  seen[$m]=1
  for d in $(modinfo -k "$kver" -F depends "$m" 2>/dev/null | tr ',' ' '); do
    add_module "$d"
  done
  load_order+=("$m")
}
for m in can can-raw can-dev vcan; do
  modinfo -k "$kver" -n "$m" >/dev/null 2>&1 || die "module $m not found for kernel $kver"
  add_module "$m"
done

# --- 3. project binaries --------------------------------------------------------------
mkdir -p "$work"
if [ $build -eq 1 ]; then
  say "cargo build --bin hil --bin bench-controller"
  cargo build --bin hil --bin bench-controller || die "cargo build failed"
  say "cargo test -p bench_can --test it --no-run"
  cargo test -p bench_can --test it --no-run --message-format=json >"$work/build.json" \
    || die "cargo test --no-run failed"
fi
if [ $build -eq 1 ]; then
  # cargo's JSON names the test binary; bench_can's is the one under deps/it-*.
  itbin=$(grep -o '"executable":"[^"]*/deps/it-[^"]*"' "$work/build.json" | tail -1 | cut -d'"' -f4)
else
  # The newest it-* test binary that has the vcan:: tests (other crates have an `it` too).
  # grep reads all of --list: `grep -q` would stop early, the binary would die of SIGPIPE
  # and pipefail would call the match a failure.
  itbin=$(ls -1t target/debug/deps/it-* 2>/dev/null | grep -v '\.d$' \
    | while read -r f; do "$f" --list 2>/dev/null | grep '^vcan::' >/dev/null && echo "$f" && break; done || true)
fi
[ -x "${itbin:-}" ] || die "bench_can's integration-test binary not found (cargo test -p bench_can --test it --no-run)"
for b in hil bench-controller; do
  [ -x "target/debug/$b" ] || die "target/debug/$b missing (cargo build --bin $b)"
done

# --- 4. the initramfs -------------------------------------------------------------------
say "initramfs: kernel $kver, modules ${load_order[*]}"
stage=$work/root
rm -rf "$stage"
mkdir -p "$stage"/{bin,sbin,usr/bin,usr/sbin,lib/modules,proc,sys,dev,tmp,run,etc,work}
cp /bin/busybox "$stage/bin/busybox"
for app in $("$stage/bin/busybox" --list-full); do
  [ -e "$stage/$app" ] || ln -s /bin/busybox "$stage/$app"
done

# A binary, and every shared library it needs (and the dynamic loader) at the same path.
copy_libs() {
  local f=$1 lib
  for lib in $(ldd "$f" 2>/dev/null | grep -o '/[^ ]*' || true); do
    [ -e "$stage$lib" ] && continue
    mkdir -p "$stage$(dirname "$lib")"
    cp -L "$lib" "$stage$lib"
  done
}
# Copy to DEST (a path in the VM); project binaries lose their debug info (smaller image).
put_bin() {
  local src=$1 dest=$2
  mkdir -p "$stage$(dirname "$dest")"
  rm -f "$stage$dest"
  case "$src" in
    "$root"/*) strip --strip-debug -o "$stage$dest" "$src" ;;
    *) cp -L "$src" "$stage$dest" ;;
  esac
  copy_libs "$src"
}
for t in candump cansend cangen canplayer; do
  put_bin "$(command -v $t)" "/usr/bin/$t"
done
put_bin /usr/sbin/ip /usr/sbin/ip # iproute2: busybox ip cannot `type vcan`
put_bin "$root/target/debug/hil" /usr/bin/hil
put_bin "$root/target/debug/bench-controller" /usr/bin/bench-controller
put_bin "$itbin" /usr/bin/bench_can-it

: >"$stage/lib/modules/load.list"
for m in "${load_order[@]}"; do
  src=$(modinfo -k "$kver" -n "$m")
  dst=$stage/lib/modules/$m.ko
  case "$src" in
    *.ko.xz) xz -dc "$src" >"$dst" ;;
    *.ko.zst) zstd -qdc "$src" >"$dst" ;;
    *.ko.gz) gzip -dc "$src" >"$dst" ;;
    *.ko) cp "$src" "$dst" ;;
    *) die "module $m: unknown format $src" ;;
  esac
  echo "$m" >>"$stage/lib/modules/load.list"
done

cp "$here/init" "$stage/init"
cp "$here/checks.sh" "$stage/checks.sh"
chmod +x "$stage/init" "$stage/checks.sh"
cp "$root/fixtures/bench.dbc" "$stage/work/bench.dbc"
# The shipped bucket scenario and what it names (plant parameters, gains; the default
# binding and its DBC), at the same relative paths, for the `hil run` checks.
for f in scenarios/bucket_step.toml plants/bench_cylinder.toml gains/pid_bench.toml \
  bindings/bench.toml bench.dbc; do
  mkdir -p "$stage/work/fixtures/$(dirname "$f")"
  cp "$root/fixtures/$f" "$stage/work/fixtures/$f"
done
{
  echo "KVER=$kver"
  echo "BUILD_HOST=$(uname -n)"
  echo "HOST_START=$t_start"
} >"$stage/etc/microvm.env"

initrd=$work/initramfs.cpio.gz
(cd "$stage" && find . -print0 | cpio --null -o -H newc --quiet | gzip -1) >"$initrd"
say "initramfs $(du -h "$initrd" | cut -f1) ($(($(date +%s) - t_start)) s so far)"
[ $keep -eq 1 ] || rm -rf "$stage"

# --- 5. boot ------------------------------------------------------------------------------
# q35, not microvm: under TCG Debian's kernel finds no timer to calibrate the TSC against
# on microvm (no HPET, no ACPI PM timer) and hangs at "Marking TSC unstable".
# TCG, not KVM, unless asked: where /dev/kvm exists but nested virtualisation does not
# work, a KVM guest hangs silently until the timeout.
machine=${HIL_MICROVM_MACHINE:-q35}
accel=${HIL_MICROVM_ACCEL:-tcg}
console=$work/console.log
cmdline="console=ttyS0 panic=-1 quiet loglevel=3 rdinit=/init"
say "booting: qemu-system-x86_64 -M $machine -accel $accel -m ${mem}M -smp 2 (timeout ${timeout_s}s)"
t_boot=$(date +%s)
set +e
timeout --kill-after=10 "$timeout_s" qemu-system-x86_64 \
  -M "$machine" -accel "$accel" -cpu max -m "${mem}M" -smp 2 -no-reboot \
  -nodefaults -display none -serial stdio -monitor none \
  -kernel "$kernel" -initrd "$initrd" -append "$cmdline" </dev/null \
  | tr -d '\r' | tee "$console"
rc=${PIPESTATUS[0]}
set -e
t_end=$(date +%s)

# --- 6. verdict --------------------------------------------------------------------------
passed=$(grep -c '^PASS ' "$console" || true)
failed=$(grep -c '^FAIL ' "$console" || true)
closing=$(grep -E '^[0-9]+ passed, [0-9]+ failed$' "$console" | tail -1 || true)
say "VM: $((t_end - t_boot)) s from qemu start to power-off; $((t_end - t_start)) s in all; console in ${console#"$root"/}"
if [ -z "$closing" ]; then
  [ "$rc" -eq 124 ] && why="timed out after ${timeout_s}s" || why="qemu exited with status $rc"
  say "FAILED: no closing line from the VM ($why): crash, hang or kernel panic; $passed passed, $failed failed before that"
  exit 1
fi
if [ "$closing" != "$passed passed, $failed failed" ]; then
  say "FAILED: closing line '$closing' disagrees with the check lines ($passed PASS, $failed FAIL)"
  exit 1
fi
if [ "$failed" -ne 0 ]; then
  say "FAILED: $closing"
  grep '^FAIL ' "$console" >&2
  exit 1
fi
say "ok: $closing"
