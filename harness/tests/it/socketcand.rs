//! `hil bus socketcand` as a process: bad input and exit codes, a port in use, `--exec`
//! (substitution, the command's exit, no orphan on SIGTERM), and `socketcan:` without
//! an interface in the other bus commands.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use crate::common::{Running, run, serve, workspace};

const T: Duration = Duration::from_secs(30);

fn listening_addr(p: &mut Running) -> String {
    listening(p).0
}

/// Where the server listens and what a client opens (`CHANNEL TOKEN`, the token read
/// from the file its listening line names; `CHANNEL` without a token file).
fn listening(p: &mut Running) -> (String, String) {
    let line = p.wait_stderr("(socketcand raw mode)", T);
    let addr = line
        .split(" on ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .unwrap_or_else(|| panic!("no address in {line:?}"))
        .to_string();
    // "clients open 'CHANNEL TOKEN'"; a build without tokens said "as channel 'CHANNEL'"
    // (kept readable so the regression tests can run against such a build).
    let channel = ["clients open '", "as channel '"]
        .iter()
        .find_map(|marker| line.split(marker).nth(1))
        .and_then(|s| s.split(' ').next())
        .unwrap_or_else(|| panic!("no channel in {line:?}"))
        .trim_end_matches(['\'', ';'])
        .to_string();
    (addr, open_as(&line, &channel))
}

/// `channel` and the token of the file `line` names, if it names one.
pub fn open_as(line: &str, channel: &str) -> String {
    match line.split("access token in ").nth(1) {
        Some(rest) => {
            let path = rest.split(' ').next().unwrap();
            let token = std::fs::read_to_string(path).unwrap();
            format!("{channel} {}", token.trim())
        }
        None => channel.to_string(),
    }
}

#[test]
fn a_second_server_on_a_port_in_use_fails_clearly_with_exit_1() {
    let _bus = serve("scd-inuse", &[]);
    let mut first = Running::spawn(&[
        "bus",
        "socketcand",
        "--bus",
        "virtual:scd-inuse",
        "--listen",
        "127.0.0.1:0",
    ]);
    let addr = listening_addr(&mut first);
    let d = run(&[
        "bus",
        "socketcand",
        "--bus",
        "virtual:scd-inuse",
        "--listen",
        &addr,
    ]);
    assert_eq!(d.code, Some(1), "{}", d.stderr);
    assert!(
        d.stderr
            .contains(&format!("cannot listen on {addr}: address already in use"))
            && d.stderr.contains("--listen HOST:PORT"),
        "{}",
        d.stderr
    );
    // The first one is unharmed: it still greets.
    let mut s = TcpStream::connect(&addr).unwrap();
    s.set_read_timeout(Some(T)).unwrap();
    let mut hi = [0u8; 6];
    s.read_exact(&mut hi).unwrap();
    assert_eq!(&hi, b"< hi >");
    first.signal(libc::SIGTERM);
    let d = first.finish(T);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    assert!(d.stderr.contains("stopped: 1 clients"), "{}", d.stderr);
}

#[test]
fn bad_buses_and_addresses_are_invalid_input_or_absent_buses() {
    for (args, code, want) in [
        (vec!["--bus", "socketcan:"], 2, "missing interface name"),
        (vec!["--bus", "pcan:usb1"], 2, "unknown backend 'pcan'"),
        (
            vec!["--bus", "virtual:scd-nobody-serves-this"],
            1,
            "no virtual bus named",
        ),
        (
            vec!["--bus", "virtual:x", "--listen", "localhost"],
            2,
            "invalid value 'localhost'",
        ),
        (vec!["--bus", "virtual:x", "--", "true"], 2, "--exec"),
    ] {
        let mut all = vec!["bus", "socketcand"];
        all.extend_from_slice(&args);
        let d = run(&all);
        assert_eq!(d.code, Some(code), "{args:?}: {}", d.stderr);
        assert!(d.stderr.contains(want), "{args:?}: {}", d.stderr);
    }
}

#[test]
fn socketcan_without_an_interface_is_invalid_input_everywhere() {
    let scenario = workspace().join("fixtures/scenarios/bucket_step.toml");
    for args in [
        vec!["bus", "dump", "socketcan:"],
        vec!["bus", "send", "socketcan:", "123#00"],
        vec!["run", scenario.to_str().unwrap(), "--bus", "socketcan:"],
    ] {
        let d = run(&args);
        assert_eq!(d.code, Some(2), "{args:?}: {}", d.stderr);
        assert!(
            d.stderr.contains("'socketcan:'") && d.stderr.contains("missing interface name"),
            "{args:?}: {}",
            d.stderr
        );
    }
}

#[test]
fn exec_gets_the_address_and_its_exit_decides_ours() {
    let _bus = serve("scd-exec", &[]);
    let base = [
        "bus",
        "socketcand",
        "--bus",
        "virtual:scd-exec",
        "--listen",
        "127.0.0.1:0",
        "--exec",
        "--",
    ];
    let with = |cmd: &[&str]| {
        let mut a: Vec<&str> = base.to_vec();
        a.extend_from_slice(cmd);
        run(&a)
    };
    let d = with(&["sh", "-c", "echo {host} {port} {channel}"]);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    let words: Vec<&str> = d.stdout.split_whitespace().collect();
    assert_eq!(words.len(), 3, "{}", d.stdout);
    assert_eq!((words[0], words[2]), ("127.0.0.1", "scd-exec"));
    assert!(words[1].parse::<u16>().is_ok_and(|p| p > 0), "{}", d.stdout);
    assert!(
        d.stderr.contains(&format!("on 127.0.0.1:{}", words[1])),
        "{}",
        d.stderr
    );

    let d = with(&["sh", "-c", "exit 7"]);
    assert_eq!(d.code, Some(3), "{}", d.stderr);
    assert!(
        d.stderr.contains("the --exec command exited with status 7"),
        "{}",
        d.stderr
    );

    let d = with(&["/nonexistent/controller"]);
    assert_eq!(d.code, Some(3), "{}", d.stderr);
    assert!(
        d.stderr.contains("cannot start `/nonexistent/controller`"),
        "{}",
        d.stderr
    );
}

#[test]
fn sigterm_stops_the_server_and_its_command_leaving_no_orphan() {
    let _bus = serve("scd-term", &[]);
    let mut p = Running::spawn(&[
        "bus",
        "socketcand",
        "--bus",
        "virtual:scd-term",
        "--listen",
        "127.0.0.1:0",
        "--exec",
        "--",
        "sleep",
        "60",
    ]);
    let line = p.wait_stderr("started `sleep 60`", T);
    let pid: libc::pid_t = line
        .rsplit("(pid ")
        .next()
        .and_then(|s| s.trim_end_matches(')').parse().ok())
        .unwrap_or_else(|| panic!("no pid in {line:?}"));
    let t0 = Instant::now();
    p.signal(libc::SIGTERM);
    let d = p.finish(T);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    assert!(d.stderr.contains("(stopped by hil)"), "{}", d.stderr);
    assert!(t0.elapsed() < Duration::from_secs(10));
    // SAFETY: signal 0 only checks for existence.
    assert!(
        unsafe { libc::kill(pid, 0) } != 0,
        "sleep {pid} outlived hil bus socketcand"
    );
}

/// The bus going away under a client (its `hil bus serve` stopped) ends the server and
/// its `--exec` command: nothing is left waiting for a bus that will not come back.
#[test]
fn the_bus_going_away_ends_the_server_and_its_command() {
    let bus = serve("scd-gone", &[]);
    let mut p = Running::spawn(&[
        "bus",
        "socketcand",
        "--bus",
        "virtual:scd-gone",
        "--listen",
        "127.0.0.1:0",
        "--exec",
        "--",
        "sleep",
        "60",
    ]);
    let (addr, open) = listening(&mut p);
    let line = p.wait_stderr("started `sleep 60`", T);
    let pid: libc::pid_t = line
        .rsplit("(pid ")
        .next()
        .and_then(|s| s.trim_end_matches(')').parse().ok())
        .unwrap_or_else(|| panic!("no pid in {line:?}"));
    let mut s = TcpStream::connect(&addr).unwrap();
    s.set_read_timeout(Some(T)).unwrap();
    let mut buf = [0u8; 6];
    s.read_exact(&mut buf).unwrap();
    s.write_all(format!("< open {open} >").as_bytes()).unwrap();
    s.read_exact(&mut buf).unwrap();
    assert_eq!(&buf, b"< ok >");
    p.wait_stderr("opened: channel 'scd-gone'", T);
    bus.signal(libc::SIGTERM);
    let d = p.finish(T);
    assert_eq!(d.code, Some(1), "{}", d.stderr);
    assert!(
        d.stderr.contains("bus error") && d.stderr.contains("the bus failed under a client"),
        "{}",
        d.stderr
    );
    // SAFETY: signal 0 only checks for existence.
    assert!(
        unsafe { libc::kill(pid, 0) } != 0,
        "sleep {pid} outlived hil bus socketcand"
    );
}

/// `hil bus socketcand --bus BUS --listen 127.0.0.1:0 EXTRA...` once it listens: the
/// process, its address, and what a client opens.
fn socketcand(bus: &str, extra: &[&str]) -> (Running, String, String) {
    let mut args = vec!["bus", "socketcand", "--bus", bus, "--listen", "127.0.0.1:0"];
    args.extend_from_slice(extra);
    let mut p = Running::spawn(&args);
    let (addr, open) = listening(&mut p);
    (p, addr, open)
}

/// A TCP connection to `addr` whose reads give up after [`T`].
fn connect(addr: &str) -> TcpStream {
    let s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(T)).unwrap();
    s
}

/// The next element `< ... >` from `s` (what came before it skipped).
fn element(s: &mut TcpStream) -> String {
    let mut el = Vec::new();
    let mut byte = [0u8; 1];
    while el.last() != Some(&b'>') {
        match s.read(&mut byte) {
            Ok(1) => el.push(byte[0]),
            other => panic!(
                "no element: {other:?}, got {:?}",
                String::from_utf8_lossy(&el)
            ),
        }
    }
    let text = String::from_utf8_lossy(&el).into_owned();
    text[text.find('<').unwrap_or(0)..].to_string()
}

/// hi, open (`channel`, perhaps with a token), rawmode; the first `< error ... >`
/// instead of an answer is returned.
fn handshake(s: &mut TcpStream, channel: &str) -> Result<(), String> {
    for (answer, next) in [
        ("< hi >", format!("< open {channel} >")),
        ("< ok >", "< rawmode >".to_string()),
    ] {
        let el = element(s);
        if el != answer {
            return Err(el);
        }
        s.write_all(next.as_bytes()).unwrap();
    }
    match element(s) {
        ok if ok == "< ok >" => Ok(()),
        el => Err(el),
    }
}

/// Issue 5: out of file descriptors (about 200 clients at `ulimit -n 1024`), `hil bus
/// socketcand` took the failure to open the bus for one more client for the bus gone,
/// and stopped serving everyone (exit 1). Now that client is told why, naming the
/// limit, and the others are served on; a place that comes free is taken again.
#[test]
fn regression_socketcand_out_of_descriptors_refuses_one_client_and_keeps_serving() {
    let _bus = serve("scd-fds", &[]);
    let mut cmd = crate::common::hil();
    cmd.args([
        "bus",
        "socketcand",
        "--bus",
        "virtual:scd-fds",
        "--listen",
        "127.0.0.1:0",
    ]);
    crate::common::with_descriptor_limit(&mut cmd, 40);
    let mut p = Running::start(cmd);
    let (addr, open) = listening(&mut p);
    let mut clients = Vec::new();
    let refusal = loop {
        assert!(clients.len() < 40, "40 clients and no refusal");
        let mut s = connect(&addr);
        match handshake(&mut s, &open) {
            Ok(()) => clients.push(s),
            Err(el) => break el,
        }
    };
    assert!(refusal.starts_with("< error "), "{refusal}");
    crate::common::assert_names_the_descriptor_limit(&refusal, 40);
    assert!(clients.len() >= 2, "only {} served", clients.len());
    // The others are served on: a frame from one reaches another.
    clients[0].write_all(b"< send 123 1 aa >").unwrap();
    while !element(&mut clients[1]).starts_with("< frame 123 ") {}
    // And a newcomer gets in once two have left.
    drop(clients.drain(..2));
    let deadline = Instant::now() + T;
    while let Err(el) = handshake(&mut connect(&addr), &open) {
        assert!(Instant::now() < deadline, "never let in again: {el}");
        std::thread::sleep(Duration::from_millis(50));
    }
    p.signal(libc::SIGTERM);
    let d = p.finish(T);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    assert!(d.stderr.contains(") refused: "), "{}", d.stderr);
}

/// Issue 8: on loopback any local user could open the channel and put frames on a
/// private bus (an `EStop_Req`), bypassing the virtual bus's 0700 directory. Now, by
/// default, the channel opens only with the access token, which is in a file only we can
/// read (and in the `--exec` command's environment, not on its command line);
/// `--allow-any-local-user` opens it to all, and says so.
#[test]
fn regression_socketcand_on_loopback_needs_the_token_by_default() {
    let _bus = serve("scd-token", &[]);
    let mut bus = bench_can::virtual_bus::Client::connect("scd-token").unwrap();
    bench_can::CanBus::set_recv_own(&mut bus, false).unwrap();
    let estop = "< send 014 3 a2 31 1 >";
    let (p, addr, open) = socketcand("virtual:scd-token", &[]);
    let (channel, token) = open.split_once(' ').expect("a token by default");
    assert_eq!(channel, "scd-token");
    assert!(
        token.len() == 32 && token.bytes().all(|b| b.is_ascii_hexdigit()),
        "{token}"
    );
    // The file: ours alone, in the private socket directory.
    let dir = bench_can::virtual_bus::socket_dir().unwrap();
    let file = dir.join(format!("socketcand-{addr}.token").replace(':', "-"));
    let meta = std::fs::symlink_metadata(&file).unwrap();
    assert_eq!(std::os::unix::fs::MetadataExt::mode(&meta) & 0o777, 0o600);
    // Without the token: refused, and nothing reaches the bus.
    let mut s = connect(&addr);
    let refusal = handshake(&mut s, "scd-token").unwrap_err();
    assert!(refusal.contains("needs its access token"), "{refusal}");
    let _ = s.write_all(estop.as_bytes());
    assert!(
        bench_can::CanBus::recv_timeout(&mut bus, Duration::from_millis(300))
            .unwrap()
            .is_none(),
        "a client without the token put a frame on the bus"
    );
    // With it: served.
    let mut s = connect(&addr);
    handshake(&mut s, &open).unwrap();
    s.write_all(estop.as_bytes()).unwrap();
    let rx = bench_can::CanBus::recv_timeout(&mut bus, T)
        .unwrap()
        .unwrap();
    assert_eq!(bench_can::frame::raw_id(&rx.frame), 0x014);
    p.signal(libc::SIGTERM);
    let d = p.finish(T);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    assert!(
        d.stderr.contains("refused: gave no access token"),
        "{}",
        d.stderr
    );
    assert!(!file.exists(), "the token file outlived the server");

    // --exec: the token in the command's environment.
    let d = run(&[
        "bus",
        "socketcand",
        "--bus",
        "virtual:scd-token",
        "--listen",
        "127.0.0.1:0",
        "--exec",
        "--",
        "sh",
        "-c",
        "echo \"$HIL_SOCKETCAND_TOKEN\"",
    ]);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    assert_eq!(d.stdout.trim().len(), 32, "{}", d.stdout);

    // --allow-any-local-user: the plain channel opens, with a warning saying so.
    let (p, addr, open) = socketcand("virtual:scd-token", &["--allow-any-local-user"]);
    assert_eq!(open, "scd-token");
    handshake(&mut connect(&addr), "scd-token").unwrap();
    p.signal(libc::SIGTERM);
    let d = p.finish(T);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    assert!(
        d.stderr.contains(
            "warning: --allow-any-local-user: every user of this machine can send frames"
        ),
        "{}",
        d.stderr
    );
}
