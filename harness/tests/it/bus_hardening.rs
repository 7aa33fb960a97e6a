//! The virtual bus against a hostile or exhausted machine: a socket directory planted by
//! another user, stale sockets of crashed brokers, a broker at its descriptor limit.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use bench_can::virtual_bus::{Client, fresh_name};
use bench_can::{BusError, CanBus};

use crate::common::{Running, assert_names_the_descriptor_limit, hil, with_descriptor_limit};

/// `hil ARGS` whose socket directory is the default for `tmpdir` as `$TMPDIR`:
/// `<tmpdir>/hil-vbus-<uid>` (no `$HIL_VBUS_DIR`, no `$XDG_RUNTIME_DIR`).
fn hil_with_tmpdir(tmpdir: &Path, args: &[&str]) -> Command {
    let mut cmd = hil();
    cmd.args(args)
        .env("TMPDIR", tmpdir)
        .env_remove("HIL_VBUS_DIR")
        .env_remove("XDG_RUNTIME_DIR");
    cmd
}

/// `hil bus serve NAME` with that `$TMPDIR`, which must fail with exit 1: its stderr.
fn serve_refused(tmpdir: &Path, name: &str) -> String {
    let d = Running::start(hil_with_tmpdir(tmpdir, &["bus", "serve", name]))
        .finish(Duration::from_secs(30));
    d.assert_code(1);
    d.stderr
}

/// Issue 7: another local user who creates `$TMPDIR/hil-vbus-<uid>` as a symlink to a
/// directory of root's (here: of ours, which is the same when the tests run as root)
/// made `hil bus serve` chmod that directory 0700 and create its socket there. Now the
/// link is refused with a clear error (exit 1) and the directory is left as it was.
#[test]
fn regression_socket_dir_symlink_is_refused_not_followed() {
    let tmp = tempfile::tempdir().unwrap();
    let victim = tmp.path().join("victim");
    std::fs::create_dir(&victim).unwrap();
    std::fs::set_permissions(&victim, std::fs::Permissions::from_mode(0o755)).unwrap();
    // SAFETY: geteuid cannot fail.
    let uid = unsafe { libc::geteuid() };
    let link = tmp.path().join(format!("hil-vbus-{uid}"));
    std::os::unix::fs::symlink(&victim, &link).unwrap();
    let stderr = serve_refused(tmp.path(), "planted");
    assert!(
        stderr.contains(&format!("virtual bus directory {}", link.display()))
            && stderr.contains("is a symbolic link")
            && stderr.contains("refusing to follow it"),
        "{stderr}"
    );
    let meta = std::fs::metadata(&victim).unwrap();
    assert_eq!(meta.mode() & 0o777, 0o755, "the link's target was chmodded");
    assert_eq!(
        std::fs::read_dir(&victim).unwrap().count(),
        0,
        "a socket was created in the link's target"
    );
}

/// The same directory made by another user (a real directory this time), or left open
/// to others: refused, unchanged.
#[test]
fn socket_dir_of_another_user_or_open_to_others_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    // SAFETY: geteuid cannot fail.
    let uid = unsafe { libc::geteuid() };
    let dir = tmp.path().join(format!("hil-vbus-{uid}"));
    std::fs::create_dir(&dir).unwrap();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
    let stderr = serve_refused(tmp.path(), "open");
    assert!(
        stderr.contains("mode 0777 lets group or others in"),
        "{stderr}"
    );
    assert_eq!(std::fs::metadata(&dir).unwrap().mode() & 0o777, 0o777);
    if uid == 0 {
        // Root can give it away: owned by nobody now.
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
        std::os::unix::fs::chown(&dir, Some(65534), None).unwrap();
        let stderr = serve_refused(tmp.path(), "theirs");
        assert!(
            stderr.contains("owned by uid 65534, not by us (uid 0)"),
            "{stderr}"
        );
    }
}

/// Item 10, end to end: the first broker of a process (here `hil bus serve`) clears the
/// socket directory of the sockets that crashed brokers left, and keeps a live one.
#[test]
fn regression_stale_hil_run_sockets_are_removed_at_start() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("vbus");
    bench_can::virtual_bus::ensure_private_dir(&dir).unwrap();
    let serve = |name: &str| {
        let mut cmd = hil();
        cmd.args(["bus", "serve", name]).env("HIL_VBUS_DIR", &dir);
        let mut p = Running::start(cmd);
        p.wait_stderr(&format!("serving virtual:{name}"), T);
        p
    };
    // Pids beyond pid_max (at most 2^22): both owners are gone, as far as names tell.
    let live = serve("hil-run-999999998-0");
    let crashed = serve("hil-run-999999999-0");
    crashed.signal(libc::SIGKILL);
    crashed.finish(T);
    let live_sock = dir.join("hil-run-999999998-0.sock");
    let crashed_sock = dir.join("hil-run-999999999-0.sock");
    assert!(crashed_sock.exists(), "SIGKILL leaves the socket behind");
    // A minute old, both (`-h`: the socket itself): no broker takes that long from bind
    // to listen.
    let touched = Command::new("touch")
        .args(["-h", "-d", "1 minute ago"])
        .args([&live_sock, &crashed_sock])
        .status()
        .unwrap();
    assert!(touched.success());
    let clears = serve("clears");
    assert!(
        !crashed_sock.exists(),
        "the crashed broker's socket is left"
    );
    assert!(live_sock.exists(), "the live socket was removed");
    for p in [clears, live] {
        p.signal(libc::SIGTERM);
        p.finish(T).assert_code(0);
    }
}

const T: std::time::Duration = Duration::from_secs(20);

/// CPU time (user + system) process `pid` has used so far.
fn cpu_time(pid: u32) -> Duration {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    // Fields after the command's closing parenthesis: state is the 3rd, utime the 14th.
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<u64> = rest
        .split(' ')
        .skip(11)
        .take(2)
        .map(|v| v.parse().unwrap())
        .collect();
    // SAFETY: sysconf has no failure mode for _SC_CLK_TCK.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Duration::from_secs_f64((f[0] + f[1]) as f64 / hz)
}

/// Joins bus `name` and waits until the broker has taken us in (or refused us).
fn join(name: &str) -> Result<Client, BusError> {
    let mut c = Client::connect(name).expect("the kernel queues the connection");
    c.set_recv_own(false).map(|()| c)
}

/// Issue 6: a broker at its descriptor limit spun on its listener (2.6 s of CPU in 3 s)
/// and left the newcomer waiting for "no statistics reply", reported as a malformed
/// message. Now the newcomer is told, naming the limit, and the broker rests and serves on.
#[test]
fn regression_broker_at_its_descriptor_limit_refuses_clearly_without_spinning() {
    let name = fresh_name("fdlimit");
    let mut cmd = hil();
    cmd.args(["bus", "serve", &name]);
    with_descriptor_limit(&mut cmd, 16);
    let mut server = Running::start(cmd);
    server.wait_stderr("serving virtual:", T);
    let mut joined = Vec::new();
    let refusal = loop {
        assert!(joined.len() < 16, "16 participants and no refusal");
        match join(&name) {
            Ok(c) => joined.push(c),
            Err(e) => break e,
        }
    };
    let text = refusal.to_string();
    assert!(matches!(refusal, BusError::Refused { .. }), "{text}");
    assert_names_the_descriptor_limit(&text, 16);
    assert!(joined.len() >= 2, "only {} joined", joined.len());
    // A newcomer waiting, and the broker does not spin.
    let waiting = Client::connect(&name).unwrap();
    let cpu = cpu_time(server.pid());
    std::thread::sleep(Duration::from_secs(1));
    let used = cpu_time(server.pid()) - cpu;
    assert!(used < Duration::from_millis(300), "{used:?} of CPU in 1 s");
    drop(waiting);
    // The others are served on.
    let f = bench_can::frame::build(0x123, &[1, 2], false, 0).unwrap();
    joined[0].send(&f).unwrap();
    let got = joined[1].recv_timeout(T).unwrap().expect("a frame");
    assert_eq!(got.frame, f);
    // And a newcomer gets in once a participant has left.
    drop(joined.pop());
    let deadline = Instant::now() + T;
    while let Err(e) = join(&name) {
        assert!(Instant::now() < deadline, "never let in again: {e}");
        std::thread::sleep(Duration::from_millis(50));
    }
    server.signal(libc::SIGTERM);
    let d = server.finish(T);
    d.assert_code(0);
    assert!(
        d.stderr.contains("refused: the broker of virtual:"),
        "{}",
        d.stderr
    );
}
