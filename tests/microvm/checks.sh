#!/bin/sh
# The checks run inside the microVM (busybox sh), as root, on a kernel with vcan.
#
# Each check prints `PASS name` or `FAIL name: reason` (a failing check's output comes
# first, indented with `  | `); `INFO ...` lines are informational. The last line is
# `N passed, N failed`, which run.sh requires. Checks run in order; a check is a shell
# function that returns non-zero after `why "reason"`.
#
# Interfaces: vcan0 (classical MTU 16) and vcan1 (CAN FD, mtu 72).
#
# Issue 7's `hil run` checks come last: hil-run-bucket-lockstep (the shipped bucket step
# in lockstep over socketcan:vcan0 with bench-controller, criteria passed),
# candump-capture-equals-log (`candump -L vcan0` during that run decodes to the same
# frames and count as the harness's bus.log) and realtime-500hz-10s (real time, 500 Hz,
# 10 s; its figures are INFO lines: an emulated CPU is slow).
#
# estop-by-cansend: `cansend vcan0 014#...` mid-run; the next tick's Plant_Status must
# show Plant_EStop=1 (the runner reads what arrived between two ticks before it publishes
# the next one, in lockstep as in real time).
#
# PENDING: checks that run but are not counted yet (`pending NAME FUNCTION`); none now.
PENDING=""

export PATH=/usr/sbin:/usr/bin:/sbin:/bin
export RUST_BACKTRACE=1
. /etc/microvm.env
W=/tmp/w
mkdir -p "$W"
cd "$W" || exit 1
passed=0
failed=0

pass() {
  echo "PASS $1"
  passed=$((passed + 1))
}
fail() {
  echo "FAIL $1: $2"
  failed=$((failed + 1))
}
# info TEXT: an INFO line on the console from inside a check (its other output goes to a
# file, shown only on failure).
info() { echo "INFO $*" >&3; }
# why REASON: the reason a check gives for failing.
why() { echo "$*" >"$W/why"; }

# check NAME FUNCTION [ARGS...]: runs the function, its output to a file, shown on failure.
check() {
  name=$1
  shift
  rm -f "$W/why"
  # fd 3 is the console, for `info` lines of passing checks.
  if "$@" 3>&1 >"$W/$name.out" 2>&1; then
    pass "$name"
  else
    st=$?
    tail -n 40 "$W/$name.out" | sed 's/^/  | /'
    if [ -s "$W/why" ]; then fail "$name" "$(cat "$W/why")"; else fail "$name" "exit status $st"; fi
  fi
}

# pending NAME FUNCTION: runs a check that is not counted yet (see PENDING): its result
# is an INFO line.
pending() {
  name=$1
  shift
  rm -f "$W/why"
  if "$@" 3>&1 >"$W/$name.out" 2>&1; then
    echo "INFO pending $name: passed this time (not counted)"
  else
    echo "INFO pending $name: failed (not counted): $(cat "$W/why" 2>/dev/null)"
  fi
}

# receivers IFACE: CAN_RAW sockets bound to IFACE with the catch-all filter, from the
# kernel's receive lists. Used to know that a dumper has opened its socket (no sleeps).
receivers() {
  awk -v i="$1" '/^receive list/ { all = ($0 ~ /rx_all/) } all && $1 == i { n++ } END { print n + 0 }' \
    /proc/net/can/rcvlist_all
}
# wait_receivers IFACE N: until at least N catch-all sockets are bound to IFACE (10 s).
wait_receivers() {
  k=0
  while [ "$(receivers "$1")" -lt "$2" ]; do
    k=$((k + 1))
    if [ $k -gt 200 ]; then
      why "only $(receivers "$1") of $2 receivers bound to $1 after 10 s"
      return 1
    fi
    usleep 50000
  done
}
# wait_pid PID WHAT: waits for a background job, fails if it failed.
wait_pid() {
  if ! wait "$1"; then
    why "$2 failed (status $?)"
    return 1
  fi
}
# Strips the timestamp of candump -L lines: "(1.000000) vcan0 123#11" -> "vcan0 123#11".
frames_of() { sed 's/^([0-9]*\.[0-9]*) //' "$1"; }

# --- setup ---------------------------------------------------------------------------
load_modules() {
  for m in $(cat /lib/modules/load.list); do
    insmod "/lib/modules/$m.ko" || {
      why "insmod $m.ko failed"
      return 1
    }
  done
  for m in can can_raw can_dev vcan; do
    grep -q "^$m " /proc/modules || {
      why "$m not in /proc/modules"
      return 1
    }
  done
}
# iproute2's ip, by full path: this busybox sh runs its own applets before $PATH.
IP=/usr/sbin/ip
# vcan's default MTU is CANFD_MTU (72) on current kernels: vcan0 is set to 16 (classical)
# so that FD frames are refused there, vcan1 is set to 72 explicitly.
make_interfaces() {
  $IP link add dev vcan0 type vcan && $IP link set vcan0 mtu 16 && $IP link set up vcan0 || {
    why "ip link add dev vcan0 type vcan; ip link set vcan0 mtu 16 up"
    return 1
  }
  $IP link add dev vcan1 type vcan && $IP link set vcan1 mtu 72 && $IP link set up vcan1 || {
    why "ip link add dev vcan1 type vcan; ip link set vcan1 mtu 72 up"
    return 1
  }
  $IP -details link show vcan0 && $IP -details link show vcan1 || {
    why "ip -details link show"
    return 1
  }
  [ "$(cat /sys/class/net/vcan0/mtu)" = 16 ] || {
    why "vcan0 mtu $(cat /sys/class/net/vcan0/mtu), expected 16"
    return 1
  }
  [ "$(cat /sys/class/net/vcan1/mtu)" = 72 ] || {
    why "vcan1 mtu $(cat /sys/class/net/vcan1/mtu), expected 72"
    return 1
  }
}

# --- (a) bench_can's SocketCAN backend: its integration tests, vcan:: module ---------
# One PASS/FAIL line per test, named vcan::TEST; ignored tests are INFO (known gaps).
bench_can_tests() {
  HIL_VCAN_TESTS=1 VCAN_IFACE=vcan0 VCAN_FD_IFACE=vcan1 \
    timeout 120 /usr/bin/bench_can-it --test-threads=1 vcan:: >"$W/vcan-tests.out" 2>&1
  st=$?
  grep -E '^test vcan::' "$W/vcan-tests.out" >"$W/vcan-tests.lines"
  while read -r _ t _ r rest; do
    case "$r" in
      ok) pass "$t" ;;
      ignored*) echo "INFO $t ignored:${rest#,}" ;;
      *)
        # The test's captured output: from its "---- NAME stdout ----" to the next section.
        awk -v h="---- $t stdout ----" '$0 == h { on = 1; next } on && (/^---- / || /^failures:/) { exit } on' \
          "$W/vcan-tests.out" >"$W/$t.out"
        sed 's/^/  | /' "$W/$t.out"
        fail "$t" "$(grep -v -e '^$' -e 'panicked at' -e '^note:' "$W/$t.out" | head -n 1 | cut -c1-240)"
        ;;
    esac
  done <"$W/vcan-tests.lines"
  n=$(grep -c . "$W/vcan-tests.lines")
  if [ "$st" -ne 0 ] && ! grep -q FAILED "$W/vcan-tests.lines"; then
    tail -n 30 "$W/vcan-tests.out" | sed 's/^/  | /'
    fail bench_can-vcan-tests "the test binary exited with status $st without a failing test (crash?)"
  elif [ "$n" -lt 5 ]; then
    tail -n 30 "$W/vcan-tests.out" | sed 's/^/  | /'
    fail bench_can-vcan-tests "only $n vcan:: tests ran"
  fi
  echo "INFO bench_can vcan:: $(grep -E '^test result' "$W/vcan-tests.out")"
}

# --- (b) can-utils and the project's tools on the same SocketCAN interface -----------

# cansend -> hil bus dump
cansend_seen_by_hil_dump() {
  timeout 20 hil bus dump socketcan:vcan0 --count 1 >"$W/hd.log" &
  p=$!
  wait_receivers vcan0 1 || return 1
  cansend vcan0 123#DEADBEEF || {
    why "cansend failed"
    return 1
  }
  wait_pid $p "hil bus dump" || return 1
  cat "$W/hd.log"
  grep -Eq '^\([0-9]+\.[0-9]{6}\) vcan0 123#DEADBEEF$' "$W/hd.log" || {
    why "hil bus dump wrote '$(cat "$W/hd.log")', expected '(SEC.USEC) vcan0 123#DEADBEEF'"
    return 1
  }
}

# candump_one IFACE OUT CMD...: the line candump -L -n 1 writes for the frame CMD sends.
candump_one() {
  ifc=$1
  out=$2
  shift 2
  timeout 20 candump -L -n 1 "$ifc" >"$out" &
  p=$!
  wait_receivers "$ifc" 1 || return 1
  "$@" 2>"$W/send.err"
  st=$?
  wait_pid $p candump || return 1
  return $st
}
# hil bus send -> candump -L: candump's line is that of the same frame sent by cansend.
same_as_cansend() { # IFACE FRAME...
  ifc=$1
  shift
  for f in "$@"; do
    candump_one "$ifc" "$W/ref.log" cansend "$ifc" "$f" || {
      why "cansend $ifc $f failed"
      return 1
    }
    ref=$(frames_of "$W/ref.log")
    candump_one "$ifc" "$W/cd.log" hil bus send "socketcan:$ifc" "$f"
    st=$?
    got=$(frames_of "$W/cd.log")
    echo "cansend $f -> $ref; hil bus send $f -> $got"
    if [ $st -ne 0 ]; then
      cat "$W/send.err"
      why "hil bus send socketcan:$ifc $f exited $st ($(head -n 1 "$W/send.err")); candump -L saw '$got'"
      return 1
    fi
    [ "$got" = "$ref" ] || {
      why "hil bus send $f: candump -L saw '$got', but '$ref' for cansend $f"
      return 1
    }
  done
}
hil_send_seen_by_candump() {
  same_as_cansend vcan0 123#DEADBEEF 1ABCDE0F#0102030405060708 7FF# 321#R 321#R4
}
# CAN FD frames on vcan1 (mtu 72), BRS and ESI flags included.
hil_send_fd_seen_by_candump() {
  d48=000102030405060708090A0B0C0D0E0F101112131415161718191A1B1C1D1E1F202122232425262728292A2B2C2D2E2F
  same_as_cansend vcan1 "230##1$d48" 123##0DEADBEEF "1000000A##3$d48"
}

# hil bus dump and candump -L, listening together, write the same log: same lines, same
# kernel timestamps. FRAMES are sent by cangen ARGS (random ids, lengths and payloads).
same_log_as_candump() { # IFACE COUNT CANGEN-ARGS...
  ifc=$1
  n=$2
  shift 2
  before=$(receivers "$ifc")
  timeout 60 candump -L -n "$n" "$ifc" >"$W/c.log" &
  pc=$!
  timeout 60 hil bus dump "socketcan:$ifc" --count "$n" >"$W/h.log" &
  ph=$!
  wait_receivers "$ifc" $((before + 2)) || return 1
  cangen "$ifc" -n "$n" "$@" || {
    why "cangen $ifc -n $n $* failed"
    return 1
  }
  wait_pid $pc candump || return 1
  wait_pid $ph "hil bus dump" || return 1
  lc=$(grep -c . "$W/c.log")
  lh=$(grep -c . "$W/h.log")
  head -n 3 "$W/h.log"
  [ "$lc" -eq "$n" ] && [ "$lh" -eq "$n" ] || {
    why "candump wrote $lc lines, hil bus dump $lh, cangen sent $n"
    return 1
  }
  if ! cmp -s "$W/c.log" "$W/h.log"; then
    if [ "$(frames_of "$W/c.log" | md5sum)" = "$(frames_of "$W/h.log" | md5sum)" ]; then
      diff "$W/c.log" "$W/h.log" | head -n 10
      why "same frames, different timestamps (first: candump $(head -c 19 "$W/c.log"), hil $(head -c 19 "$W/h.log"))"
    else
      diff "$W/c.log" "$W/h.log" | head -n 20
      why "the logs differ in frames (diff above: < candump, > hil)"
    fi
    return 1
  fi
}
same_log_mixed() { same_log_as_candump vcan0 200 -g 1 -e; }
same_log_fd() { same_log_as_candump vcan1 200 -g 1 -f -b; }

# Known frames of fixtures/bench.dbc, sent with cansend, recorded by `candump -L`,
# decoded by `hil bus decode`: EStop_Req (Harness, Button), Plant_Status Running, then
# EStop with SafeState, Sync tick 5 at 2 ms. Byte 0 is the CRC-8/SAE-J1850 over the data
# id and bytes 1.. (computed offline with a CRC whose check value "123456789" -> 0x4B is
# right), alive counters 1, 2, 3, 0.
BENCH_FRAMES="014#A23101 300#99220000 300#61430003 010#1550000000007D00"
candump_log_decodes_through_the_dbc() {
  timeout 20 candump -L -n 4 vcan0 >"$W/bench.log" &
  p=$!
  wait_receivers vcan0 1 || return 1
  for f in $BENCH_FRAMES; do cansend vcan0 "$f" || return 1; done
  wait_pid $p candump || return 1
  cat "$W/bench.log"
  hil bus decode "$W/bench.log" >"$W/decoded.txt" || {
    why "hil bus decode exited $?"
    return 1
  }
  cat "$W/decoded.txt"
  [ "$(grep -c . "$W/decoded.txt")" -eq 4 ] || {
    why "$(grep -c . "$W/decoded.txt") decoded lines for 4 frames"
    return 1
  }
  # Decoded timestamps are candump's.
  [ "$(cut -d' ' -f1 "$W/decoded.txt")" = "$(sed 's/^(\([^)]*\)).*/\1/' "$W/bench.log")" ] || {
    why "decoded timestamps differ from the log's"
    return 1
  }
  for want in \
    'EStop_Req .*EStop_Req_Alive=1 EStop_Source=3 (Harness) EStop_Reason=1 (Button)$' \
    'Plant_Status .*Plant_Status_Alive=2 Plant_Mode=2 (Running) .*Plant_SafeState=0 Plant_EStop=0$' \
    'Plant_Status .*Plant_Status_Alive=3 Plant_Mode=4 (EStop) .*Plant_SafeState=1 Plant_EStop=1$' \
    'Sync .*Sync_Alive=0 Sync_Tick=5 Sync_Period=0.002000 s$'; do
    grep -q "$want" "$W/decoded.txt" || {
      why "no decoded line matches '$want'"
      return 1
    }
  done
}

# A log written by `hil bus dump --log`, replayed by canplayer, recorded by candump: the
# frames are those of the log, in order (canplayer reads the project's log format).
canplayer_replays_a_hil_log() {
  timeout 20 hil bus dump socketcan:vcan0 --count 4 --log "$W/hil.log" &
  p=$!
  wait_receivers vcan0 1 || return 1
  for f in $BENCH_FRAMES; do cansend vcan0 "$f" || return 1; done
  wait_pid $p "hil bus dump" || return 1
  cat "$W/hil.log"
  timeout 20 candump -L -n 4 vcan0 >"$W/replayed.log" &
  p=$!
  wait_receivers vcan0 1 || return 1
  canplayer -I "$W/hil.log" vcan0=vcan0 || {
    why "canplayer -I hil.log failed"
    return 1
  }
  wait_pid $p candump || return 1
  [ "$(frames_of "$W/hil.log")" = "$(frames_of "$W/replayed.log")" ] || {
    diff "$W/hil.log" "$W/replayed.log"
    why "canplayer's replay of the hil log differs from it"
    return 1
  }
}

# --- (c) `hil run` over SocketCAN ------------------------------------------------------
F=/work/fixtures
BUCKET_STEP=$F/scenarios/bucket_step.toml
# The binaries were built elsewhere: the bench protocol's default binding and DBC are where
# this image put them, not in the build's workspace (hil and bench-controller look there
# when these are unset).
export HIL_DEFAULT_BINDING=$F/bindings/bench.toml HIL_BENCH_DBC=$F/bench.dbc

# json_get FILE DOTTED.KEY: a value of report.json (pretty-printed by serde_json: one key
# per line), e.g. `json_get report.json can.deadline_misses`. Keys inside arrays are not
# reachable; busybox has no jq.
json_get() {
  awk -v want="$2" '
    {
      key = ""; rest = $0
      if (match($0, /"[^"]*": /)) { key = substr($0, RSTART + 1, RLENGTH - 4); rest = substr($0, RSTART + RLENGTH) }
      sub(/^[ \t]+/, "", rest)
      if (rest ~ /^\{/) { depth++; stack[depth] = key; next }
      if ($0 ~ /^[ \t]*\}/) { depth--; next }
      path = ""
      for (i = 2; i <= depth; i++) path = path stack[i] "."
      if (path key == want) { v = rest; sub(/,$/, "", v); gsub(/"/, "", v); print v; exit }
    }' "$1"
}

# The shipped bucket step, lockstep, over vcan0, with `candump -L vcan0` recording beside
# it; the capture is compared by candump_capture_equals_log.
hil_run_bucket_lockstep() {
  before=$(receivers vcan0)
  candump -L vcan0 >"$W/lock-candump.log" &
  cd_pid=$!
  wait_receivers vcan0 $((before + 1)) || return 1
  timeout 120 hil run "$BUCKET_STEP" --bus socketcan:vcan0 --out "$W/lock" >"$W/lock.out" 2>&1
  st=$?
  # candump writes what it has and exits on SIGINT.
  kill -INT $cd_pid
  wait $cd_pid
  cat "$W/lock.out"
  [ -s "$W/lock/report.json" ] || {
    why "hil run exited $st without a report.json"
    return 1
  }
  verdict=$(json_get "$W/lock/report.json" verdict)
  info "lockstep over vcan0: verdict $verdict, sim $(json_get "$W/lock/report.json" sim_time_s) s in" \
    "$(json_get "$W/lock/report.json" wall_time_s) s wall, $(json_get "$W/lock/report.json" can.frames_total) frames," \
    "latency p50 $(json_get "$W/lock/report.json" can.latency_us.p50) us p99 $(json_get "$W/lock/report.json" can.latency_us.p99) us"
  [ "$st" -eq 0 ] && [ "$verdict" = pass ] || {
    why "hil run --bus socketcan:vcan0 exited $st, verdict '$verdict' ($(json_get "$W/lock/report.json" reason))"
    return 1
  }
  [ "$(json_get "$W/lock/report.json" bus)" = socketcan:vcan0 ] || {
    why "report.json bus is '$(json_get "$W/lock/report.json" bus)', not socketcan:vcan0"
    return 1
  }
}

# candump's capture of that run and the harness's bus.log decode through the DBC to the
# same frames, as many as report.json counts. Compared over the run's window (candump
# also sees what the controller sends after the harness has closed its log) and as sets
# of frames: frames of two senders in flight at once (the harness's last reference
# frame, the controller's answer) may be listed in either order; the order and the raw
# timestamps are reported as INFO.
candump_capture_equals_log() {
  [ -s "$W/lock/bus.log" ] && [ -s "$W/lock-candump.log" ] || {
    why "no bus.log or candump capture from hil-run-bucket-lockstep"
    return 1
  }
  hil bus decode "$W/lock/bus.log" >"$W/lock-log.dec" || {
    why "hil bus decode bus.log exited $?"
    return 1
  }
  hil bus decode "$W/lock-candump.log" >"$W/lock-cd.dec" || {
    why "hil bus decode of candump's capture exited $?"
    return 1
  }
  cut -d' ' -f2- "$W/lock-log.dec" >"$W/lock-log.frames"
  cut -d' ' -f2- "$W/lock-cd.dec" >"$W/lock-cd.all"
  nl=$(grep -c . "$W/lock-log.frames")
  nall=$(grep -c . "$W/lock-cd.all")
  # candump's lines from bus.log's first frame to its last.
  set -- $(awk -v a="$(head -n 1 "$W/lock-log.frames")" -v b="$(tail -n 1 "$W/lock-log.frames")" \
    '$0 == a && !s { s = NR } $0 == b { e = NR } END { print s + 0, e + 0 }' "$W/lock-cd.all")
  first=$1
  last=$2
  [ "$first" -gt 0 ] && [ "$last" -ge "$first" ] || {
    why "candump's capture ($nall frames) does not contain bus.log's first and last frames"
    return 1
  }
  sed -n "${first},${last}p" "$W/lock-cd.all" >"$W/lock-cd.frames"
  nc=$(grep -c . "$W/lock-cd.frames")
  outside=$((nall - nc))
  if [ $outside -gt 0 ]; then
    info "candump saw $outside frames outside the harness's log: $(awk -v s="$first" -v e="$last" 'NR < s || NR > e { print $1 }' "$W/lock-cd.all" | sort | uniq -c | tr -s ' \n' ' ')"
  fi
  sort "$W/lock-log.frames" >"$W/lock-log.sorted"
  sort "$W/lock-cd.frames" >"$W/lock-cd.sorted"
  if ! cmp -s "$W/lock-log.sorted" "$W/lock-cd.sorted"; then
    diff "$W/lock-log.sorted" "$W/lock-cd.sorted" | head -n 20
    why "decoded frames differ (< bus.log, > candump, sorted): bus.log $nl frames, candump $nc in the run's window"
    return 1
  fi
  total=$(json_get "$W/lock/report.json" can.frames_total)
  [ "$nl" -eq "$nc" ] && [ "$nl" -eq "${total:-0}" ] || {
    why "bus.log $nl frames, candump $nc, report.json can.frames_total $total"
    return 1
  }
  moved=$(diff "$W/lock-log.frames" "$W/lock-cd.frames" | grep -c '^<')
  # The raw lines (kernel timestamps included), sorted: the same when both read the same
  # kernel timestamps.
  sort "$W/lock/bus.log" >"$W/lock-log.raw"
  sed -n "${first},${last}p" "$W/lock-candump.log" | sort >"$W/lock-cd.raw"
  if cmp -s "$W/lock-log.raw" "$W/lock-cd.raw"; then raw="the same raw lines, timestamps included"; else
    raw="raw lines differ, e.g. bus.log '$(diff "$W/lock-log.raw" "$W/lock-cd.raw" | grep -m1 '^<' | cut -c3-)' candump '$(diff "$W/lock-log.raw" "$W/lock-cd.raw" | grep -m1 '^>' | cut -c3-)'"; fi
  info "candump -L vcan0 and bus.log: $nl frames each, the same decoded frames; $moved listed in another order; $raw"
}

# EStop_Req from the Harness for Button, alive 1: 014#A23101. Byte 0 is the DBC's CRC-8
# over data id 14 00 and bytes 31 01 (computed with cantools and the CRC of
# examples/python/p_controller.py; the runner checks it, a wrong CRC would not latch).
ESTOP_FRAME=014#A23101
estop_by_cansend() {
  # Long enough not to end by itself: the E-stop ends it (exit 3, controller_fault).
  timeout 120 hil run "$BUCKET_STEP" --bus socketcan:vcan0 --duration 60 --out "$W/estop" >"$W/estop.out" 2>&1 &
  run_pid=$!
  # Once 50 ticks have gone by (Sync frames, id 010), the frame goes in mid-run.
  timeout 60 candump -L -n 50 vcan0,010:7FF >/dev/null || {
    kill $run_pid 2>/dev/null
    why "no 50 Sync frames on vcan0 within 60 s"
    return 1
  }
  cansend vcan0 $ESTOP_FRAME || {
    why "cansend vcan0 $ESTOP_FRAME failed"
    return 1
  }
  wait $run_pid
  st=$?
  cat "$W/estop.out"
  [ -s "$W/estop/bus.log" ] || {
    why "hil run exited $st without a bus.log"
    return 1
  }
  hil bus decode "$W/estop/bus.log" >"$W/estop.dec" || {
    why "hil bus decode bus.log exited $?"
    return 1
  }
  # From the request on: the Syncs until the first Plant_Status showing the E-stop. The
  # tick the request arrived in may still report Running (its status was on its way); the
  # next tick's must show it: exactly one Sync in between.
  awk '/ EStop_Req / && !on { on = 1; print; next }
    on && / Sync / { syncs++ }
    on && / Plant_Status / && !/Plant_EStop=1/ { print "running " $0 }
    on && / Plant_Status .*Plant_EStop=1/ { print; print "syncs " syncs + 0; exit }' \
    "$W/estop.dec" >"$W/estop.after"
  cut -c1-160 "$W/estop.after"
  grep -q ' EStop_Req .*EStop_Source=3 (Harness) EStop_Reason=1 (Button)' "$W/estop.after" || {
    why "bus.log has no EStop_Req from the Harness for Button"
    return 1
  }
  grep -q '^[0-9.]* Plant_Status .*Plant_Mode=4 (EStop) .*Plant_SafeState=1 Plant_EStop=1$' "$W/estop.after" || {
    why "no Plant_Status in mode EStop with Plant_SafeState=1 Plant_EStop=1 after the EStop_Req"
    return 1
  }
  syncs=$(sed -n 's/^syncs //p' "$W/estop.after")
  [ "$syncs" -eq 1 ] || {
    why "$syncs Syncs between the EStop_Req and the first Plant_Status showing it (expected 1: the next tick)"
    return 1
  }
  same_tick=$(grep -c '^running ' "$W/estop.after")
  [ "$st" -eq 3 ] && grep -q '"kind": "estop"' "$W/estop/report.json" || {
    why "hil run exited $st (expected 3, controller_fault by E-stop) or report.json has no estop event"
    return 1
  }
  info "E-stop by cansend: shown by the next tick's Plant_Status ($same_tick status of the request's own tick still Running); run ended at $(json_get "$W/estop/report.json" sim_time_s) s: $(json_get "$W/estop/report.json" reason)"
}

# Real time at 500 Hz (the scenario's 2 ms period) for 10 s over vcan0. Informational:
# the figures are INFO lines; the check fails only if the run could not be carried out
# (no report, a harness error). The watchdog is relaxed so that a slow emulated CPU still
# runs the whole 10 s.
realtime_500hz_10s() {
  awk -v f="$F" '
    /^mode = / { print "mode = \"realtime\""; next }
    /^duration = / { print "duration = 10.0"; next }
    { gsub(/\.\.\/plants\//, f "/plants/"); gsub(/\.\.\/gains\//, f "/gains/"); print }
    /^\[controller\]/ { print "max_consecutive_misses = 1000000"; print "heartbeat_timeout_s = 10.0" }
  ' "$BUCKET_STEP" >"$W/rt.toml"
  grep -E '^(mode|duration|max_consecutive_misses|heartbeat_timeout_s) ' "$W/rt.toml"
  timeout 120 hil run "$W/rt.toml" --bus socketcan:vcan0 --out "$W/rt" >"$W/rt.out" 2>&1
  st=$?
  cat "$W/rt.out"
  r=$W/rt/report.json
  [ -s "$r" ] && [ "$st" -le 3 ] || {
    why "hil run --mode realtime exited $st$([ -s "$r" ] || echo ' without a report.json')"
    return 1
  }
  info "realtime 500 Hz over vcan0: verdict $(json_get "$r" verdict), sim $(json_get "$r" sim_time_s) s in $(json_get "$r" wall_time_s) s wall;" \
    "deadline misses $(json_get "$r" can.deadline_misses), late commands $(json_get "$r" realtime.late_commands), ticks late by a period $(json_get "$r" realtime.ticks_late_by_a_period)"
  info "realtime cycle lateness us: p50 $(json_get "$r" realtime.cycle_lateness_us.p50) p99 $(json_get "$r" realtime.cycle_lateness_us.p99)" \
    "max $(json_get "$r" realtime.cycle_lateness_us.max); Sync->Valve_Cmd latency us: p50 $(json_get "$r" can.latency_us.p50)" \
    "p99 $(json_get "$r" can.latency_us.p99) max $(json_get "$r" can.latency_us.max); plant step us p99 $(json_get "$r" realtime.plant_step_us.p99);" \
    "SCHED_FIFO $(json_get "$r" realtime.granted.sched_fifo) cpu $(json_get "$r" realtime.granted.cpu) mlock $(json_get "$r" realtime.granted.mlock)"
}

# --- run -----------------------------------------------------------------------------
check modules-loaded load_modules
check vcan-interfaces make_interfaces
bench_can_tests
check cansend-seen-by-hil-dump cansend_seen_by_hil_dump
check hil-send-seen-by-candump hil_send_seen_by_candump
check hil-send-fd-seen-by-candump hil_send_fd_seen_by_candump
check hil-dump-equals-candump-classic same_log_mixed
check hil-dump-equals-candump-fd same_log_fd
check candump-log-decodes-through-dbc candump_log_decodes_through_the_dbc
check canplayer-replays-hil-log canplayer_replays_a_hil_log
check hil-run-bucket-lockstep hil_run_bucket_lockstep
check candump-capture-equals-log candump_capture_equals_log
check estop-by-cansend estop_by_cansend
check realtime-500hz-10s realtime_500hz_10s

read -r up _ </proc/uptime
echo "INFO kernel $(uname -r) ($KVER), $(nproc) CPUs, checks done ${up} s after the kernel started"
[ -z "$PENDING" ] || echo "INFO pending checks (issue 7, run but not counted): $PENDING"
echo "$passed passed, $failed failed"
