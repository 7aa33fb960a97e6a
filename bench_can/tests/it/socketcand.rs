//! The socketcand server on a virtual bus, driven by raw TCP clients that speak the
//! protocol byte for byte: handshake, frames both ways, several clients, malformed
//! commands, clients leaving mid-element, a refused channel, a port in use, the hold
//! after `< rawmode >`. (python-can itself is the client of the harness's end-to-end
//! tests, harness/tests/it/interop.rs.)

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bench_can::frame;
use bench_can::log::parse_frame;
use bench_can::socketcand::{
    Access, Event, EventKind, Running, Server, ServerConfig, SocketcandError,
};
use bench_can::virtual_bus::{BrokerThread, Client};
use bench_can::{CanAnyFrame, CanBus};

use crate::common::served_bus;

const WAIT: Duration = Duration::from_secs(10);
/// The fixture's access token, and how a client opens its channel with it.
const TOKEN: &str = "0123456789abcdef0123456789abcdef";
const OPEN: &str = "< open vcan0 0123456789abcdef0123456789abcdef >";

struct Fixture {
    _broker: BrokerThread,
    name: String,
    server: Running,
    events: Arc<Mutex<Vec<Event>>>,
}

fn serve(config: impl FnOnce(&mut ServerConfig)) -> Fixture {
    let (broker, name) = served_bus("scd");
    let mut cfg = ServerConfig::new("vcan0", Access::token(TOKEN).unwrap());
    config(&mut cfg);
    let server = Server::bind("127.0.0.1:0".parse().unwrap(), cfg).expect("binds");
    let spec = format!("virtual:{name}");
    let events = Arc::new(Mutex::new(Vec::new()));
    let sink = Arc::clone(&events);
    let server = server
        .spawn(
            Arc::new(move || bench_can::open(&spec)),
            Arc::new(move |e: Event| sink.lock().unwrap().push(e)),
        )
        .expect("serves");
    Fixture {
        _broker: broker,
        name,
        server,
        events,
    }
}

impl Fixture {
    fn addr(&self) -> SocketAddr {
        self.server.local_addr()
    }

    fn participant(&self) -> Client {
        let mut c = Client::connect(&self.name).expect("joins");
        c.set_recv_own(false).unwrap(); // settled on the bus when this returns
        c
    }

    /// Waits for an event of `kind` (of any client) and returns it.
    fn wait_event(&self, kind: EventKind) -> Event {
        let deadline = Instant::now() + WAIT;
        loop {
            if let Some(e) = self.events.lock().unwrap().iter().find(|e| e.kind == kind) {
                return e.clone();
            }
            assert!(
                Instant::now() < deadline,
                "no {kind} event; events: {:?}",
                self.events.lock().unwrap()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn count(&self, kind: EventKind) -> usize {
        self.events
            .lock()
            .unwrap()
            .iter()
            .filter(|e| e.kind == kind)
            .count()
    }
}

/// A socketcand client at the byte level.
struct Tcp {
    s: TcpStream,
    buf: Vec<u8>,
}

impl Tcp {
    fn connect(addr: SocketAddr) -> Tcp {
        let s = TcpStream::connect(addr).expect("connects");
        s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
        Tcp { s, buf: Vec::new() }
    }

    /// Connects, and goes through hi, open, rawmode.
    fn raw(addr: SocketAddr) -> Tcp {
        let mut t = Tcp::connect(addr);
        assert_eq!(t.element(), "< hi >");
        t.send(OPEN);
        assert_eq!(t.element(), "< ok >");
        t.send("< rawmode >");
        assert_eq!(t.element(), "< ok >");
        t
    }

    fn send(&mut self, text: &str) {
        self.s.write_all(text.as_bytes()).unwrap();
    }

    /// Reads what is there within `wait` (the bytes, as text).
    fn read_for(&mut self, wait: Duration) -> String {
        let deadline = Instant::now() + wait;
        let mut chunk = [0u8; 4096];
        while Instant::now() < deadline {
            match self.s.read(&mut chunk) {
                Ok(0) => break,
                Ok(n) => self.buf.extend_from_slice(&chunk[..n]),
                Err(_) => {}
            }
        }
        String::from_utf8(std::mem::take(&mut self.buf)).unwrap()
    }

    /// The next element `< ... >` (fails the test after 10 s).
    fn element(&mut self) -> String {
        let deadline = Instant::now() + WAIT;
        let mut chunk = [0u8; 4096];
        loop {
            if let Some(end) = self.buf.iter().position(|&b| b == b'>') {
                let el: Vec<u8> = self.buf.drain(..=end).collect();
                return String::from_utf8(el).unwrap().trim_start().to_string();
            }
            assert!(
                Instant::now() < deadline,
                "no element within {WAIT:?}; have {:?}",
                String::from_utf8_lossy(&self.buf)
            );
            match self.s.read(&mut chunk) {
                Ok(0) => panic!(
                    "server closed; have {:?}",
                    String::from_utf8_lossy(&self.buf)
                ),
                Ok(n) => self.buf.extend_from_slice(&chunk[..n]),
                Err(_) => {}
            }
        }
    }

    /// Whether the server has closed the connection (within 10 s).
    fn closed_by_server(&mut self) -> bool {
        let deadline = Instant::now() + WAIT;
        let mut chunk = [0u8; 256];
        while Instant::now() < deadline {
            match self.s.read(&mut chunk) {
                Ok(0) => return true,
                Ok(n) => self.buf.extend_from_slice(&chunk[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => return true,
                Err(_) => {}
            }
        }
        false
    }
}

fn f(text: &str) -> CanAnyFrame {
    parse_frame(text).unwrap()
}

/// `< frame ID SEC.USEC DATA >` -> (ID, DATA), checking the timestamp's form.
fn frame_fields(el: &str) -> (String, String) {
    let parts: Vec<&str> = el.split(' ').collect();
    assert!(
        parts.len() == 6 && parts[0] == "<" && parts[1] == "frame" && parts[5] == ">",
        "{el:?}"
    );
    let (sec, usec) = parts[3].split_once('.').expect("SEC.USEC");
    assert!(sec.parse::<u64>().is_ok() && usec.len() == 6, "{el:?}");
    (parts[2].to_string(), parts[4].to_string())
}

fn recv(bus: &mut Client) -> CanAnyFrame {
    bus.recv_timeout(WAIT)
        .unwrap()
        .expect("a frame on the bus")
        .frame
}

#[test]
fn handshake_then_frames_both_ways() {
    let fx = serve(|_| {});
    let mut bus = fx.participant();
    let mut t = Tcp::raw(fx.addr());
    // Bus -> client, as socketcand writes it.
    bus.send(&f("123#1122334455")).unwrap();
    assert_eq!(
        frame_fields(&t.element()),
        ("123".into(), "1122334455".into())
    );
    bus.send(&f("1ABCDE0F#")).unwrap();
    assert_eq!(frame_fields(&t.element()), ("1ABCDE0F".into(), "".into()));
    // Client -> bus, written as python-can writes it (hex length, unpadded bytes).
    t.send("< send 020 8 a2 1 0 0 0 0 0 10 >");
    assert_eq!(recv(&mut bus), f("020#A201000000000010"));
    t.send("< send 00000123 1 ff >");
    assert_eq!(recv(&mut bus), f("00000123#FF"));
    // Its own frames do not come back to it: the next element is the echo's answer.
    t.send("< echo >");
    assert_eq!(t.element(), "< echo >");
    fx.wait_event(EventKind::RawMode);
    let stats = fx.server.stats();
    assert_eq!(
        (stats.frames_to_bus, stats.frames_to_clients),
        (2, 2),
        "{stats:?}"
    );
}

#[test]
fn several_clients_see_each_other_and_not_themselves() {
    let fx = serve(|_| {});
    let mut bus = fx.participant();
    let mut clients: Vec<Tcp> = (0..3).map(|_| Tcp::raw(fx.addr())).collect();
    for (i, c) in clients.iter_mut().enumerate() {
        c.send(&format!("< send 10{i} 1 {i} >"));
    }
    let mut on_bus: Vec<CanAnyFrame> = (0..3).map(|_| recv(&mut bus)).collect();
    on_bus.sort_by_key(frame::raw_id);
    assert_eq!(on_bus, vec![f("100#00"), f("101#01"), f("102#02")]);
    for (i, c) in clients.iter_mut().enumerate() {
        let mut ids: Vec<String> = (0..2).map(|_| frame_fields(&c.element()).0).collect();
        ids.sort();
        let want: Vec<String> = (0..3)
            .filter(|j| *j != i)
            .map(|j| format!("10{j}"))
            .collect();
        assert_eq!(ids, want, "client {i}");
        c.send("< echo >");
        assert_eq!(
            c.element(),
            "< echo >",
            "client {i} got more than the others' frames"
        );
    }
    assert_eq!(fx.server.stats().connected, 3);
}

#[test]
fn malformed_commands_are_answered_and_the_session_goes_on() {
    let fx = serve(|_| {});
    let mut bus = fx.participant();
    let mut t = Tcp::raw(fx.addr());
    for (bad, reply) in [
        ("< frobnicate >", "< error unknown command >"),
        ("< send 123 9 0 0 0 0 0 0 0 0 0 >", "length '9'"),
        ("< send 123 2 11 >", "length 2 but 1 data bytes"),
        ("< send 800 0 >", "above 7FF"),
        ("hello", "'hello' is not inside"),
        ("< subscribe 0 0 123 >", "not supported"),
    ] {
        t.send(bad);
        if bad == "hello" {
            // Garbage is only known as such once the next element starts.
            t.send("< echo >");
        }
        let el = t.element();
        assert!(
            el.starts_with("< error ") && el.contains(reply),
            "{bad}: {el}"
        );
        if bad == "hello" {
            assert_eq!(t.element(), "< echo >");
        }
    }
    // Still served: a good frame goes through.
    t.send("< send 123 1 ff >");
    assert_eq!(recv(&mut bus), f("123#FF"));
    assert_eq!(
        fx.count(EventKind::Malformed),
        6,
        "{:?}",
        fx.events.lock().unwrap()
    );
    assert_eq!(fx.server.stats().malformed, 6);
}

#[test]
fn a_client_leaving_mid_element_is_reported_and_the_others_go_on() {
    let fx = serve(|_| {});
    let mut bus = fx.participant();
    let mut stays = Tcp::raw(fx.addr());
    {
        let mut leaves = Tcp::raw(fx.addr());
        leaves.send("< send 123 2 1");
    }
    let e = fx.wait_event(EventKind::Disconnected);
    assert!(
        e.detail.contains("in the middle of an element") && e.detail.contains("< send 123 2 1"),
        "{e}"
    );
    // Nothing of the half command reached the bus; the other client is still served.
    bus.send(&f("321#01")).unwrap();
    assert_eq!(frame_fields(&stays.element()), ("321".into(), "01".into()));
    stays.send("< send 322 1 2 >");
    assert_eq!(recv(&mut bus), f("322#02"));
    assert_eq!(fx.server.stats().connected, 1);
    // Counted once `send` has returned, which may be after the frame is on the bus.
    let deadline = Instant::now() + WAIT;
    while fx.server.stats().frames_to_bus != 1 {
        assert!(Instant::now() < deadline, "{:?}", fx.server.stats());
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn commands_before_open_and_a_wrong_channel_are_refused() {
    let fx = serve(|_| {});
    let mut t = Tcp::connect(fx.addr());
    assert_eq!(t.element(), "< hi >");
    for cmd in ["< send 123 0 >", "< rawmode >"] {
        t.send(cmd);
        let el = t.element();
        assert!(el.contains("no bus is open"), "{cmd}: {el}");
    }
    t.send("< open can9 >");
    assert_eq!(t.element(), "< error could not open bus >");
    assert!(t.closed_by_server(), "the server keeps a refused client");
    let e = fx.wait_event(EventKind::Refused);
    assert!(
        e.detail.contains("'can9'") && e.detail.contains("'vcan0'"),
        "{e}"
    );
}

#[test]
fn a_second_server_on_the_same_port_is_a_clear_error() {
    let fx = serve(|_| {});
    let e = Server::bind(fx.addr(), ServerConfig::new("vcan0", Access::Anyone)).unwrap_err();
    assert!(matches!(e, SocketcandError::AddrInUse { .. }), "{e:?}");
    let text = e.to_string();
    assert!(
        text.contains(&fx.addr().to_string())
            && text.contains("already in use")
            && text.contains("--listen"),
        "{text}"
    );
    let e = Server::bind(
        "127.0.0.1:0".parse().unwrap(),
        ServerConfig::new("a b", Access::Anyone),
    )
    .unwrap_err();
    assert!(matches!(e, SocketcandError::BadChannel { .. }), "{e:?}");
}

/// python-can reads `< ok >` with one recv and compares it whole: frames are held back
/// until the client speaks (or the settle time passes), then delivered, none lost.
#[test]
fn frames_wait_behind_the_rawmode_ok_until_the_client_speaks() {
    let fx = serve(|c| c.rawmode_settle = Duration::from_secs(30));
    let mut bus = fx.participant();
    let mut t = Tcp::connect(fx.addr());
    assert_eq!(t.element(), "< hi >");
    t.send(OPEN);
    assert_eq!(t.element(), "< ok >");
    t.send("< rawmode >");
    assert_eq!(t.element(), "< ok >");
    // Traffic right behind the switch, before the client has said anything more.
    for i in 0..5u8 {
        bus.send(&f(&format!("12{i}#0{i}"))).unwrap();
    }
    // Nothing comes, though the frames are on the bus: they are held.
    assert_eq!(t.read_for(Duration::from_millis(300)), "");
    t.send("< echo >");
    let ids: Vec<String> = (0..5).map(|_| frame_fields(&t.element()).0).collect();
    assert_eq!(ids, ["120", "121", "122", "123", "124"]);
    assert_eq!(t.element(), "< echo >");
}

#[test]
fn can_fd_frames_go_both_ways_in_socketcand_syntax() {
    let fx = serve(|_| {});
    let mut bus = fx.participant();
    let mut t = Tcp::raw(fx.addr());
    let data: Vec<String> = (0..12).map(|i| format!("{i:x}")).collect();
    t.send(&format!("< fdsend 230 1 12 {} >", data.join(" ")));
    assert_eq!(recv(&mut bus), f("230##1000102030405060708090A0B"));
    bus.send(&f("231##1AABB")).unwrap();
    let el = t.element();
    let parts: Vec<&str> = el.split(' ').collect();
    assert_eq!(parts.len(), 7, "{el}");
    assert_eq!(
        (parts[1], parts[2], parts[5]),
        ("fdframe", "231", "AABB"),
        "{el}"
    );
    assert_eq!(
        u8::from_str_radix(parts[3], 16).unwrap() & 0x03,
        0x01,
        "BRS: {el}"
    );
}

#[test]
fn stopping_the_server_disconnects_its_clients() {
    let fx = serve(|_| {});
    let mut t = Tcp::raw(fx.addr());
    let Fixture {
        server, _broker, ..
    } = fx;
    let stats = server.stop();
    assert!(t.closed_by_server(), "a client outlived the server");
    assert_eq!((stats.clients, stats.connected), (1, 0), "{stats:?}");
    drop(_broker);
}

/// Issue 5 (the cap): connections were not capped (300 of them: 402 threads). Now one
/// over [`ServerConfig::max_clients`] is told so and disconnected, the others are served
/// on, and a place that comes free is taken again.
#[test]
fn regression_socketcand_caps_its_connections() {
    let fx = serve(|c| c.max_clients = 2);
    let mut bus = fx.participant();
    let mut first = Tcp::raw(fx.addr());
    let _second = Tcp::raw(fx.addr());
    let mut third = Tcp::connect(fx.addr());
    assert_eq!(
        third.element(),
        "< error too many clients: this server serves at most 2 at once >"
    );
    assert!(third.closed_by_server(), "a client over the cap was kept");
    let e = fx.wait_event(EventKind::Refused);
    assert!(e.detail.contains("too many clients"), "{e}");
    assert_eq!(fx.server.stats().refused, 1);
    first.send("< send 123 1 aa >");
    assert_eq!(recv(&mut bus), f("123#AA"));
    drop(first);
    // Its place comes free once its session has ended.
    let deadline = Instant::now() + WAIT;
    loop {
        let mut t = Tcp::connect(fx.addr());
        if t.element() == "< hi >" {
            break;
        }
        assert!(Instant::now() < deadline, "the freed place is never taken");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Issue 5 (the idle timeout): a client that never opened a channel was kept for ever,
/// with its thread. Now it is disconnected after [`ServerConfig::idle_timeout`], even
/// if it keeps talking; one that has opened the channel may listen in silence.
#[test]
fn regression_socketcand_disconnects_clients_that_never_open_a_channel() {
    let fx = serve(|c| c.idle_timeout = Duration::from_millis(300));
    let mut bus = fx.participant();
    let mut listener = Tcp::raw(fx.addr());
    let mut idle = Tcp::connect(fx.addr());
    assert_eq!(idle.element(), "< hi >");
    let t0 = Instant::now();
    let mut answers = 0;
    let last = loop {
        idle.send("< echo >");
        let el = idle.element();
        if el != "< echo >" {
            break el;
        }
        answers += 1;
        assert!(t0.elapsed() < WAIT, "never disconnected");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(answers >= 1, "{answers}");
    assert_eq!(
        last,
        "< error did not open the channel within 300ms of connecting: disconnected >"
    );
    assert!(idle.closed_by_server());
    assert!(
        t0.elapsed() >= Duration::from_millis(250),
        "{:?}",
        t0.elapsed()
    );
    let e = fx.wait_event(EventKind::Idle);
    assert!(e.detail.contains("within 300ms"), "{e}");
    // The raw-mode client, silent all along, is still served.
    std::thread::sleep(Duration::from_millis(300));
    bus.send(&f("124#BB")).unwrap();
    assert_eq!(
        frame_fields(&listener.element()),
        ("124".into(), "BB".into())
    );
    assert_eq!(fx.count(EventKind::Idle), 1);
}

/// Issue 8: on loopback any local user could open the channel and inject frames (an
/// `EStop_Req`) into a private bus. Now the channel opens only with the access token;
/// without it, or with a wrong one, the client is refused before the bus is opened for
/// it, and nothing it sends reaches the bus. [`Access::Anyone`] is the way back.
#[test]
fn regression_socketcand_open_needs_the_access_token() {
    let fx = serve(|_| {});
    let mut bus = fx.participant();
    for (open, event) in [
        ("< open vcan0 >", "gave no access token"),
        (
            "< open vcan0 0123456789abcdef0123456789abcdee >",
            "gave a wrong access token",
        ),
    ] {
        let mut t = Tcp::connect(fx.addr());
        assert_eq!(t.element(), "< hi >");
        // An EStop_Req right behind the open, as an intruder would send it.
        t.send(&format!("{open}< rawmode >< send 014 3 a2 31 1 >"));
        let el = t.element();
        assert!(
            el.starts_with("< error could not open bus: ") && el.contains("access token"),
            "{el}"
        );
        assert!(t.closed_by_server(), "{open}: kept");
        assert!(
            fx.events
                .lock()
                .unwrap()
                .iter()
                .any(|e| e.kind == EventKind::Refused && e.detail == event),
            "{open}: no event {event:?}"
        );
    }
    assert!(
        bus.recv_timeout(Duration::from_millis(300))
            .unwrap()
            .is_none(),
        "a refused client put a frame on the bus"
    );
    assert_eq!(fx.server.stats().frames_to_bus, 0);
    assert_eq!(fx.count(EventKind::Opened), 0);
    // With the token, the same frame goes through.
    let mut t = Tcp::raw(fx.addr());
    t.send("< send 014 3 a2 31 1 >");
    assert_eq!(recv(&mut bus), f("014#A23101"));
    // The token shows in no debug output of the settings.
    let cfg = ServerConfig::new("vcan0", Access::token(TOKEN).unwrap());
    assert!(!format!("{cfg:?}").contains(TOKEN), "{cfg:?}");
    assert!(Access::token("short").is_err());
    let Access::Token(a) = Access::random().unwrap() else {
        panic!("a token")
    };
    let Access::Token(b) = Access::random().unwrap() else {
        panic!("a token")
    };
    assert!(a.len() == 32 && a != b, "{a} {b}");
}

#[test]
fn anyone_may_open_the_channel_when_the_server_says_so() {
    let fx = serve(|c| c.access = Access::Anyone);
    let mut bus = fx.participant();
    let mut t = Tcp::connect(fx.addr());
    assert_eq!(t.element(), "< hi >");
    t.send("< open vcan0 >");
    assert_eq!(t.element(), "< ok >");
    t.send("< send 014 3 a2 31 1 >");
    assert_eq!(recv(&mut bus), f("014#A23101"));
}
