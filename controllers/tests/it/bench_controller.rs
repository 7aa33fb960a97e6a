//! The `bench-controller` process against a scripted bench on a real virtual bus.
//!
//! The bench side here is a script, not a plant: it sends each tick's frames with chosen
//! values and checks what the controller process answers. (The closed loop with the real
//! plant is the harness's end-to-end test.)

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use bench_can::CanBus;
use bench_can::virtual_bus::{Host, HostConfig, fresh_name};
use can_matrix::protocol::{
    BenchMessage, CtrlState, Cylinder, Encoder, MotionMsg, PressureMsg, Protocol, ReferenceMsg,
    SyncMsg, ValveCmdMsg,
};

struct Bench {
    host: Host,
    enc: Encoder<'static>,
    child: Child,
    tick: u32,
}

impl Drop for Bench {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Bench {
    fn start(extra: &[&str]) -> Bench {
        let name = fresh_name("ctl");
        let cfg = HostConfig {
            virtual_time: true,
            ..HostConfig::default()
        };
        let mut host = Host::bind(&name, cfg).unwrap();
        let child = Command::new(env!("CARGO_BIN_EXE_bench-controller"))
            .args(["--bus", &format!("virtual:{name}")])
            .args(extra)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        assert!(
            host.wait_for_participants(1, Duration::from_secs(10)),
            "controller joins"
        );
        Bench {
            host,
            enc: Encoder::new(Protocol::bench()),
            child,
            tick: 0,
        }
    }

    /// Waits for the next frame of the controller that decodes to `want`'s kind.
    fn next(&mut self, timeout: Duration) -> Option<BenchMessage> {
        let deadline = Instant::now() + timeout;
        while let Some(rx) = self.host.recv(Some(deadline)).unwrap() {
            if let Ok(d) = Protocol::bench().decode(&rx.frame) {
                return Some(d.message);
            }
        }
        None
    }

    fn send(&mut self, m: BenchMessage) {
        let f = self.enc.encode(&m).unwrap();
        self.host.send(&f.frame).unwrap();
    }

    /// One tick: Sync, sensors, reference; `corrupt` flips a payload bit of Motion.
    /// Returns the controller's Valve_Cmd for the tick, if any within `timeout`.
    fn tick(
        &mut self,
        pos: f64,
        reference: f64,
        corrupt: bool,
        timeout: Duration,
    ) -> Option<ValveCmdMsg> {
        let period = 0.002;
        self.host.set_virtual_time(u64::from(self.tick) * 2_000_000);
        self.send(BenchMessage::Sync(SyncMsg {
            tick: self.tick,
            period,
        }));
        let motion = self
            .enc
            .encode(&BenchMessage::Motion(
                Cylinder::Bucket,
                MotionMsg {
                    position: pos,
                    velocity: 0.0,
                    force: 0.0,
                },
            ))
            .unwrap();
        let mut frame = motion.frame;
        if corrupt {
            let mut data = bench_can::frame::payload(&frame).to_vec();
            data[3] ^= 0x10;
            frame = bench_can::frame::build(bench_can::frame::id_word(&frame), &data, false, 0)
                .unwrap();
        }
        self.host.send(&frame).unwrap();
        self.send(BenchMessage::Pressure(
            Cylinder::Bucket,
            PressureMsg {
                cap: 5e6,
                rod: 5e6,
                spool: 0.0,
            },
        ));
        let r = ReferenceMsg {
            position: reference,
            velocity: 0.0,
            acceleration: 0.0,
            jerk: 0.0,
        };
        for f in self.enc.encode_reference(Cylinder::Bucket, &r).unwrap() {
            self.host.send(&f.frame).unwrap();
        }
        self.tick += 1;
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            match self.next(deadline.saturating_duration_since(Instant::now())) {
                Some(BenchMessage::ValveCmd(c)) => return Some(c),
                Some(_) => {}
                None => break,
            }
        }
        None
    }
}

#[test]
fn answers_each_tick_once_with_the_law_and_heartbeats() {
    let mut b = Bench::start(&["--algo", "pid"]);
    match b.next(Duration::from_secs(5)) {
        Some(BenchMessage::Heartbeat(h)) => assert_eq!(h.state, CtrlState::Ready),
        other => panic!("expected the joining heartbeat, got {other:?}"),
    }
    // 1 mm below the reference: the paper's PID (Kp = 3000 V/m) commands +3 V plus its
    // derivative kick, saturated at 10 V; and the sign extends the rod.
    let first = b
        .tick(0.100, 0.101, false, Duration::from_secs(5))
        .expect("a command for tick 0");
    assert!(first.enable[0] && first.volts[0] > 2.9, "{first:?}");
    assert_eq!(
        (first.volts[1], first.volts[2]),
        (0.0, 0.0),
        "only the bucket is controlled"
    );
    // Above the reference: a negative command.
    let mut last = first;
    for _ in 0..20 {
        last = b
            .tick(0.102, 0.101, false, Duration::from_secs(5))
            .expect("one command per tick");
    }
    assert!(last.volts[0] < 0.0, "{last:?}");
    // The heartbeat of tick 10 and tick 20 went out after their commands.
    let mut beats = 0;
    while let Some(m) = b.next(Duration::from_millis(200)) {
        if let BenchMessage::Heartbeat(h) = m {
            assert_eq!(h.state, CtrlState::Active);
            beats += 1;
        }
    }
    assert!(
        beats <= 2,
        "no more than the heartbeats of ticks 10 and 20 remain: {beats}"
    );
}

#[test]
fn corrupt_sensor_frames_beyond_the_limit_command_zero_volts_and_say_so() {
    let mut b = Bench::start(&["--algo", "pid", "--fault-limit", "3"]);
    assert!(
        b.tick(0.1, 0.2, false, Duration::from_secs(5))
            .unwrap()
            .volts[0]
            > 0.0
    );
    // A corrupt Motion frame leaves the tick incomplete: no answer for it.
    for _ in 0..4 {
        assert!(b.tick(0.1, 0.2, true, Duration::from_millis(300)).is_none());
    }
    let cmd = b
        .tick(0.1, 0.2, false, Duration::from_secs(5))
        .expect("answers again");
    assert_eq!(cmd.volts[0], 0.0, "faulted: 0 V");
    assert!(!cmd.enable[0], "faulted: valves disabled");
    let _ = b.child.kill();
    let out = b.child.wait_with_output_ref();
    assert!(out.contains("commanding 0 V"), "stderr: {out}");
}

#[test]
fn sigterm_stops_it_cleanly_with_the_valves_centred() {
    let mut b = Bench::start(&["--algo", "smbc"]);
    b.tick(0.1, 0.15, false, Duration::from_secs(5))
        .expect("runs");
    // SAFETY: signalling our own child.
    unsafe { libc::kill(b.child.id() as i32, libc::SIGTERM) };
    let mut final_cmd = None;
    while let Some(m) = b.next(Duration::from_secs(2)) {
        if let BenchMessage::ValveCmd(c) = m {
            final_cmd = Some(c);
        }
    }
    let c = final_cmd.expect("a last command");
    assert_eq!((c.volts, c.enable), ([0.0; 3], [false; 3]));
    let status = b.child.wait().unwrap();
    assert!(status.success(), "{status:?}");
}

#[test]
fn a_cylinder_the_bus_does_not_carry_is_refused() {
    let mut b = Bench::start(&["--algo", "pid", "--cylinders", "bucket,arm"]);
    for _ in 0..60 {
        b.tick(0.1, 0.1, false, Duration::from_millis(20));
    }
    let deadline = Instant::now() + Duration::from_secs(5);
    let status = loop {
        if let Some(s) = b.child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "controller should have exited");
        std::thread::sleep(Duration::from_millis(10));
    };
    assert_eq!(status.code(), Some(2));
    let err = b.child.wait_with_output_ref();
    assert!(err.contains("does not carry cylinder 'arm'"), "{err}");
}

/// Reads what is left of a child's stderr.
trait StderrText {
    fn wait_with_output_ref(&mut self) -> String;
}

impl StderrText for Child {
    fn wait_with_output_ref(&mut self) -> String {
        use std::io::Read;
        let _ = self.wait();
        let mut s = String::new();
        if let Some(mut e) = self.stderr.take() {
            let _ = e.read_to_string(&mut s);
        }
        s
    }
}

#[test]
fn a_bad_gains_file_is_refused_with_its_file_line_and_field_before_the_bus_is_opened() {
    let dir = tempfile::tempdir().unwrap();
    let gains = dir.path().join("bad.toml");
    std::fs::write(
        &gains,
        "algorithm = \"smbc\"\nc = 1\nh = 150\neta = 4\nk1 = -456\nk2 = 158\n",
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_bench-controller"))
        // No such bus: the gains are refused first, so it is never opened.
        .args(["--bus", "virtual:no-such-bus-for-gains", "--algo", "smbc"])
        .arg("--gains")
        .arg(&gains)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    let want = format!("{}:5: k1: must not be negative, got -456", gains.display());
    assert!(err.contains(&want), "{err}");
}
