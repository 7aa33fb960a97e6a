//! E-stop end to end: a third process on the bus (`hil bus send`, as an operator's
//! `cansend` would) sends `EStop_Req` mid-run; the plant latches it within one tick
//! (`Plant_Status` mode `EStop`, `Plant_EStop = 1`, valves centred), the report has the
//! `estop` event with source and reason decoded, the run holds 0.1 s and ends as
//! `controller_fault` (exit 3). In lockstep and in real time.

use std::collections::VecDeque;
use std::path::Path;
use std::time::{Duration, Instant};

use bench_can::log::{LogReader, format_frame, parse_frame};
use bench_can::protocol::{
    BenchMessage, EStopMsg, EStopReason, EStopSource, Encoder, PlantMode, Protocol,
};
use bench_can::virtual_bus::{BrokerThread, Client, HostConfig, Stats, fresh_name};
use bench_can::wire_model::WireConfig;
use bench_can::{BusError, BusState, CanAnyFrame, CanBus, CanFilter, Received, Timestamp};
use harness::realtime::RealtimeOptions;
use harness::runner::{Joined, RunBus, RunOptions, run_on};
use harness::scenario::Scenario;
use plant_models::Registry;

use crate::common::{self, Running, p_controller_cmd, read, report, run_args, write_scenario};

/// `EStop_Req` from an operator's button, in cansend syntax.
fn estop_frame() -> String {
    let protocol = Protocol::bench();
    let mut enc = Encoder::new(protocol);
    let f = enc
        .encode(&BenchMessage::EStop(EStopMsg {
            source: EStopSource::Operator,
            reason: EStopReason::Button,
        }))
        .unwrap();
    let text = format_frame(&f.frame);
    assert_eq!(text, "014#5A2001", "docs/realtime.md shows this frame");
    text
}

/// Runs a long bucket step on `virtual:NAME` in `mode`, sends the E-stop from a third
/// process once the run is going, and returns the run directory's report.
fn run_and_estop(dir: &Path, mode: &str) -> (Option<i32>, serde_json::Value, String) {
    let name = fresh_name("estop-it");
    // Long enough that the E-stop, not the end, stops it.
    let sc = write_scenario(
        dir,
        "estop",
        &format!("duration = 600.0\nmode = \"{mode}\"\nbus = \"virtual:{name}\""),
        "",
        "[reference.bucket]\nkind = \"sine\"\noffset = 0.1\namplitude = 0.03\nfreq_hz = 0.5\n",
    );
    let out = dir.join("run");
    let ctrl = p_controller_cmd("");
    let mut hil = Running::spawn(&run_args(&sc, &out, Some(&ctrl), &[]));
    hil.wait_stderr("hil: running", Duration::from_secs(60));
    // Past the controller's start-up, well inside the tick loop.
    std::thread::sleep(Duration::from_millis(700));
    let bus = format!("virtual:{name}");
    let sent = common::run(&["bus", "send", &bus, &estop_frame()]);
    assert_eq!(sent.code, Some(0), "hil bus send: {}", sent.stderr);
    let done = hil.finish(Duration::from_secs(60));
    (done.code, report(&out), done.stderr)
}

/// The tick of every `Plant_Status` in the log (from the `Sync` before it), with its
/// mode and E-stop bit.
fn statuses(log: &Path) -> Vec<(u32, PlantMode, bool, bool)> {
    let protocol = Protocol::bench();
    let mut r = LogReader::open(log).unwrap();
    let mut tick = None;
    let mut out = Vec::new();
    while let Some(rec) = r.next_record().unwrap() {
        match protocol.decode(&rec.frame).map(|d| d.message) {
            Ok(BenchMessage::Sync(s)) => tick = Some(s.tick),
            Ok(BenchMessage::PlantStatus(s)) => {
                if let Some(t) = tick {
                    out.push((t, s.mode, s.estop, s.safe_state));
                }
            }
            _ => {}
        }
    }
    out
}

fn check(code: Option<i32>, r: &serde_json::Value, stderr: &str, out: &Path) {
    assert_eq!(code, Some(3), "{stderr}");
    assert_eq!(r["verdict"], "controller_fault", "{}", r["reason"]);
    let reason = r["reason"].as_str().unwrap();
    assert!(
        reason.contains("E-stop: EStop_Req from operator (button)"),
        "{reason}"
    );
    let events: Vec<&serde_json::Value> = r["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["kind"] == "estop")
        .collect();
    assert_eq!(events.len(), 1, "{}", r["faults"]);
    let e = events[0];
    assert_eq!(e["source"], "operator");
    assert_eq!(e["reason"], "button");
    assert_eq!(e["id"], "0x014");
    assert_eq!(r["fault_counts"]["estop"], 1);
    let period = r["period_s"].as_f64().unwrap();
    let t_estop = e["t_s"].as_f64().unwrap();
    let k = (t_estop / period).round() as u32;
    assert!(
        k > 0,
        "the E-stop came at tick {k}: before the run got going"
    );
    // Held 0.1 s, then ended: far before the scenario's 600 s.
    let sim = r["sim_time_s"].as_f64().unwrap();
    assert!(
        sim >= t_estop + 0.1 - 1e-9 && sim < t_estop + 0.1 + 2.0 * period,
        "sim {sim}, E-stop at {t_estop}"
    );

    // The log: running up to the E-stop's tick, E-stop from the next tick's status on.
    let st = statuses(&out.join("bus.log"));
    let first = st
        .iter()
        .find(|s| s.2)
        .unwrap_or_else(|| panic!("no Plant_Status with Plant_EStop = 1"));
    assert!(
        first.0 <= k + 1,
        "E-stop status at tick {}, request at tick {k}",
        first.0
    );
    for s in &st {
        if s.0 < first.0 {
            assert_eq!(s.1, PlantMode::Running, "tick {}", s.0);
        } else {
            assert_eq!(
                (s.1, s.2, s.3),
                (PlantMode::EStop, true, true),
                "tick {}",
                s.0
            );
        }
    }
    // Valves centred from the E-stop's tick: the applied command is 0 from there.
    let csv = read(&out.join("signals.csv"));
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let cmd = header.iter().position(|h| *h == "bucket_cmd_v").unwrap();
    let mut moving_before = false;
    for line in lines {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let tick = (v[0] / period).round() as u32;
        if tick >= first.0 {
            assert_eq!(v[cmd], 0.0, "command at tick {tick}");
            assert_eq!(v[1], 1.0, "safe_state column at tick {tick}");
        } else if v[cmd] != 0.0 {
            moving_before = true;
        }
    }
    assert!(
        moving_before,
        "the controller never drove the valve before the E-stop"
    );
}

#[test]
fn an_estop_from_a_third_process_latches_within_one_tick_in_lockstep() {
    let tmp = tempfile::tempdir().unwrap();
    let (code, r, stderr) = run_and_estop(tmp.path(), "lockstep");
    assert_eq!(r["mode"], "lockstep");
    check(code, &r, &stderr, &tmp.path().join("run"));
}

#[test]
fn an_estop_from_a_third_process_latches_within_one_tick_in_real_time() {
    let tmp = tempfile::tempdir().unwrap();
    let (code, r, stderr) = run_and_estop(tmp.path(), "realtime");
    assert_eq!(r["mode"], "realtime");
    assert!(r["realtime"].is_object(), "{r}");
    check(code, &r, &stderr, &tmp.path().join("run"));
}

/// Where, within tick [`AT_TICK`], the E-stop request reaches the bus.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Position {
    /// After tick `K - 1`'s answer, before tick `K`'s drain of what arrived meanwhile.
    BeforeDrain,
    /// After that drain, before tick `K`'s `Sync`: the case a wall-clock sender
    /// (`cansend` on vcan) hits by chance.
    BetweenDrainAndSync,
    /// After tick `K`'s `Sync`.
    AfterSync,
}

/// The tick whose window the request is put in.
const AT_TICK: u64 = 40;

/// The runner's side of a virtual bus served by another thread (so that, as on
/// SocketCAN, the bus's order is made elsewhere), with a second participant that puts
/// an `EStop_Req` on the bus at `at` within tick [`AT_TICK`]. Deterministic: each step
/// waits until the frame it relies on is in the runner's receive queue (read into
/// `queue`, handed out in order before anything newer), so the bus order is the one the
/// position names whatever the scheduler does.
struct Injecting {
    inner: Joined,
    injector: Client,
    at: Position,
    period_ns: u64,
    tick: u64,
    queue: VecDeque<Received>,
    done: bool,
}

impl Injecting {
    /// The injector sends the request; returns once the runner's side has received it.
    fn inject(&mut self) {
        self.injector
            .send(&parse_frame(&estop_frame()).unwrap())
            .unwrap();
        self.read_until(|rx| !rx.own && rx.id() == 0x014);
        self.done = true;
    }

    /// Reads the runner's side into the queue up to the first frame `stop` accepts.
    fn read_until(&mut self, stop: impl Fn(&Received) -> bool) {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            let rx = self
                .inner
                .recv(Some(deadline))
                .unwrap()
                .expect("the frame reaches the runner's side within 10 s");
            let last = stop(&rx);
            self.queue.push_back(rx);
            if last {
                return;
            }
        }
    }
}

impl CanBus for Injecting {
    fn send(&mut self, frame: &CanAnyFrame) -> Result<(), BusError> {
        let sync = bench_can::frame::raw_id(frame) == 0x010;
        if sync && self.tick == AT_TICK && !self.done && self.at == Position::BetweenDrainAndSync {
            self.inject();
        }
        self.inner.send(frame)?;
        if sync && self.tick == AT_TICK && !self.done && self.at == Position::AfterSync {
            self.read_until(|rx| rx.own && rx.id() == 0x010);
            self.inject();
        }
        Ok(())
    }
    fn recv(&mut self, deadline: Option<Instant>) -> Result<Option<Received>, BusError> {
        match self.queue.pop_front() {
            Some(rx) => Ok(Some(rx)),
            None => self.inner.recv(deadline),
        }
    }
    fn set_filters(&mut self, filters: &[CanFilter]) -> Result<(), BusError> {
        self.inner.set_filters(filters)
    }
    fn set_error_mask(&mut self, mask: u32) -> Result<(), BusError> {
        self.inner.set_error_mask(mask)
    }
    fn set_recv_own(&mut self, on: bool) -> Result<(), BusError> {
        self.inner.set_recv_own(on)
    }
    fn state(&self) -> BusState {
        self.inner.state()
    }
    fn now(&self) -> Timestamp {
        self.inner.now()
    }
    fn name(&self) -> &str {
        self.inner.name()
    }
}

impl RunBus for Injecting {
    fn set_tick_time(&mut self, ns: u64) {
        self.inner.set_tick_time(ns);
        self.tick = ns / self.period_ns;
        if self.tick == AT_TICK && !self.done && self.at == Position::BeforeDrain {
            self.inject();
        }
    }
    fn is_virtual_time(&self) -> bool {
        self.inner.is_virtual_time()
    }
    fn wire_stats(&self) -> Stats {
        self.inner.wire_stats()
    }
    fn orders_by_echo(&self) -> bool {
        self.inner.orders_by_echo()
    }
}

/// Runs a bucket sine in lockstep on a virtual bus served by a broker thread, with the
/// E-stop put on the bus at `at` in tick [`AT_TICK`]; returns the first tick whose
/// `Plant_Status` shows it and the first tick whose applied command is 0 for good.
fn estop_at(at: Position) -> (u32, u32) {
    let tmp = tempfile::tempdir().unwrap();
    let name = fresh_name("estop-pos");
    let broker = BrokerThread::spawn(&name, HostConfig::default()).unwrap();
    let bus = format!("virtual:{name}");
    let sc = write_scenario(
        tmp.path(),
        "estop_pos",
        "duration = 1.0\nmode = \"lockstep\"",
        "",
        "[reference.bucket]\nkind = \"sine\"\noffset = 0.1\namplitude = 0.03\nfreq_hz = 2.0\n",
    );
    let out = tmp.path().join("run");
    let mut scenario = Scenario::load(&sc).unwrap();
    scenario.file.controller.command = p_controller_cmd("")
        .split_whitespace()
        .map(str::to_string)
        .collect();
    let period_ns = (scenario.file.period * 1e9).round() as u64;
    let prepared = scenario
        .prepare(&Registry::with_builtins(), &out, true)
        .unwrap();
    let wire = WireConfig::default();
    let injecting = Injecting {
        inner: Joined::new(Box::new(Client::connect(&name).unwrap()), wire),
        injector: Client::connect_as(&name, "operator").unwrap(),
        at,
        period_ns,
        tick: 0,
        queue: VecDeque::new(),
        done: false,
    };
    let report = run_on(
        injecting,
        bus,
        "vbus".into(),
        prepared,
        &RunOptions::default(),
        &RealtimeOptions::default(),
    )
    .unwrap();
    drop(broker);
    let r = serde_json::to_value(&report).unwrap();
    assert_eq!(r["verdict"], "controller_fault", "{at:?}: {}", r["reason"]);
    assert_eq!(r["fault_counts"]["estop"], 1, "{at:?}");

    let st = statuses(&out.join("bus.log"));
    let shown = st
        .iter()
        .find(|s| s.2)
        .expect("a Plant_Status with E-stop")
        .0;
    for s in st.iter().filter(|s| s.0 < shown) {
        assert_eq!(s.1, PlantMode::Running, "{at:?}: tick {}", s.0);
    }
    let csv = read(&out.join("signals.csv"));
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let cmd = header.iter().position(|h| *h == "bucket_cmd_v").unwrap();
    let period = r["period_s"].as_f64().unwrap();
    let rows: Vec<(u32, f64, f64)> = lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            ((v[0] / period).round() as u32, v[1], v[cmd])
        })
        .collect();
    let centred = rows
        .iter()
        .rev()
        .take_while(|(_, safe, u)| *safe == 1.0 && *u == 0.0)
        .last()
        .expect("the run ends with the valves centred")
        .0;
    assert!(
        rows.iter().any(|(k, _, u)| *k < centred && *u != 0.0),
        "{at:?}: the controller never drove the valve before the E-stop"
    );
    (shown, centred)
}

/// The promise of docs/realtime.md, in the bus's order: a request that precedes tick K's
/// `Sync` on the bus is in tick K's `Plant_Status`, one that follows it in tick K + 1's;
/// the valves are centred from tick K's step either way. Regression: a request that
/// reached the bus between the runner's drain and its `Sync` (the microVM's
/// `estop-by-cansend` failing one run in three) waited for tick K + 1.
#[test]
fn an_estop_is_shown_by_the_first_status_after_it_on_the_bus_at_every_position_in_a_tick() {
    let k = AT_TICK as u32;
    for (at, status_tick) in [
        (Position::BeforeDrain, k),
        (Position::BetweenDrainAndSync, k),
        (Position::AfterSync, k + 1),
    ] {
        let (shown, centred) = estop_at(at);
        assert_eq!(shown, status_tick, "{at:?}: first Plant_Status with E-stop");
        assert_eq!(centred, k, "{at:?}: first tick with the valves centred");
    }
}
