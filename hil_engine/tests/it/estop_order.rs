//! The E-stop's promise in the bus's order (docs/realtime.md): a request that precedes
//! tick K's `Sync` on the bus is in tick K's `Plant_Status`, one that follows it in tick
//! K + 1's, and the valves are centred from tick K's step either way. The runner is run
//! through [`run_on`] over a bus whose order another thread makes (as on SocketCAN), with
//! the request put on the bus at each position within a tick.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use bench_can::log::{LogReader, parse_frame};
use bench_can::virtual_bus::{BrokerThread, Client, HostConfig, Stats, fresh_name};
use bench_can::wire_model::WireConfig;
use bench_can::{BusError, BusState, CanAnyFrame, CanBus, CanFilter, Received, Timestamp};
use can_matrix::protocol::{BenchMessage, PlantMode, Protocol};
use hil_engine::realtime::RealtimeOptions;
use hil_engine::report::Verdict;
use hil_engine::runner::{Joined, RunBus, RunOptions, run_on};
use hil_engine::scenario::Scenario;
use plant_models::Registry;

use crate::common::{estop_frame, p_controller_argv, write_bucket_scenario};

/// The tick of every `Plant_Status` in the log (from the `Sync` before it), with its
/// mode and E-stop bit.
fn statuses(log: &std::path::Path) -> Vec<(u32, PlantMode, bool)> {
    let protocol = Protocol::bench();
    let mut r = LogReader::open(log).unwrap();
    let mut tick = None;
    let mut out = Vec::new();
    while let Some(rec) = r.next_record().unwrap() {
        match protocol.decode(&rec.frame).map(|d| d.message) {
            Ok(BenchMessage::Sync(s)) => tick = Some(s.tick),
            Ok(BenchMessage::PlantStatus(s)) => {
                if let Some(t) = tick {
                    out.push((t, s.mode, s.estop));
                }
            }
            _ => {}
        }
    }
    out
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
    let sc = write_bucket_scenario(
        tmp.path(),
        "estop_pos",
        "duration = 1.0\nmode = \"lockstep\"",
        "[reference.bucket]\nkind = \"sine\"\noffset = 0.1\namplitude = 0.03\nfreq_hz = 2.0\n",
    );
    let out = tmp.path().join("run");
    let mut scenario = Scenario::load(&sc).unwrap();
    scenario.file.controller.command = p_controller_argv();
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
    let outcome = run_on(
        injecting,
        bus,
        "vbus".into(),
        prepared,
        &RunOptions::default(),
        &RealtimeOptions::default(),
    )
    .unwrap();
    drop(broker);
    let r = &outcome.report;
    assert_eq!(r.verdict, Verdict::ControllerFault, "{at:?}: {}", r.reason);
    assert_eq!(r.fault_counts.get("estop"), Some(&1), "{at:?}");

    let st = statuses(&out.join("bus.log"));
    let shown = st
        .iter()
        .find(|s| s.2)
        .expect("a Plant_Status with E-stop")
        .0;
    for s in st.iter().filter(|s| s.0 < shown) {
        assert_eq!(s.1, PlantMode::Running, "{at:?}: tick {}", s.0);
    }
    let csv = std::fs::read_to_string(out.join("signals.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let cmd = header.iter().position(|h| *h == "bucket_cmd_v").unwrap();
    let period = r.period_s;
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
