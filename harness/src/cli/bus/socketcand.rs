//! `hil bus socketcand --bus BUS`: a socketcand server (raw mode) on a bench_can bus, so
//! that python-can joins it with `can.Bus(interface="socketcand", ...)`.
//!
//! With `--exec -- CMD...` it also starts CMD once it is listening (`{host}`, `{port}`,
//! `{channel}` in CMD replaced by where it listens) and lives exactly as long as CMD:
//! that is how a scenario runs a python-can controller, because the runner supervises
//! one process (group) per controller. CMD is in this process's group, so the runner's
//! SIGTERM/SIGKILL to the group reaches it; it also gets SIGTERM should this process die
//! first (`PR_SET_PDEATHSIG`), so it is never orphaned.
//!
//! Access: a TCP port, loopback included, is open to every local user, and a client
//! that opens the channel can put any frame on the bus. So by default clients must
//! open `CHANNEL TOKEN` (python-can: `channel="vcan0 TOKEN"`), the token being
//! `$HIL_SOCKETCAND_TOKEN` if set, else a random one; it is written to a file only we
//! can read, `<socket dir>/socketcand-<ip>-<port>.token`, and given to the `--exec`
//! command in its environment as `HIL_SOCKETCAND_TOKEN` — never on a command line,
//! which every user can read in `/proc`. `--allow-any-local-user` drops it.

use std::io::Write;
use std::net::SocketAddr;
use std::os::unix::fs::OpenOptionsExt;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use bench_can::log::interface_name;
use bench_can::socketcand::{Access, Event, EventKind, Server, ServerConfig, SocketcandError};
use bench_can::{BusSpec, OpenError};

use super::super::signals::Stop;
use super::super::{Classify, CliResult, Exit, Failure};
use super::open_failure;

/// socketcand's own default port.
const DEFAULT_LISTEN: &str = "127.0.0.1:29536";
/// How often the foreground loop looks at signals and the child.
const POLL: Duration = Duration::from_millis(20);
/// The child's grace between SIGTERM and SIGKILL when we stop it.
const CHILD_GRACE: Duration = Duration::from_secs(1);

/// Arguments of `hil bus socketcand`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The bus to serve: virtual:NAME or socketcan:IFACE. Each client joins it as a
    /// participant of its own.
    #[arg(long)]
    bus: String,
    /// Address to listen on, HOST:PORT. Port 0 picks a free port (printed, and given to
    /// --exec as {port}). Anything but loopback lets other machines reach it: the access
    /// token then crosses the network in clear text.
    #[arg(long, default_value = DEFAULT_LISTEN, value_name = "HOST:PORT")]
    listen: SocketAddr,
    /// The channel name clients open (python-can's channel=). Default: the bus's
    /// channel (NAME of virtual:NAME, IFACE of socketcan:IFACE).
    #[arg(long)]
    channel: Option<String>,
    /// Clients served at once; one more is answered `< error too many clients ... >`
    /// and disconnected (each costs two threads and five file descriptors here, one
    /// participant's descriptor in the bus's broker).
    #[arg(long, default_value_t = 64, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=4096))]
    max_clients: u32,
    /// Seconds a client may stay connected without opening the channel (the idle
    /// timeout); then it is disconnected.
    #[arg(long, default_value_t = 10.0, value_name = "SECONDS", value_parser = positive_seconds)]
    idle_timeout: f64,
    /// Let any client open the channel without the access token: on loopback every
    /// local user, elsewhere whoever reaches the port, can then send any frame on the
    /// bus (an E-stop request, valve commands) and read all of its traffic.
    #[arg(long)]
    allow_any_local_user: bool,
    /// Start the command after `--` once listening, and exit when it exits: 0 if it
    /// exited with 0, 3 otherwise. {host}, {port} and {channel} in it are replaced.
    #[arg(long, requires = "command")]
    exec: bool,
    /// The command of --exec: `--exec -- python3 ctl.py --port {port}`.
    #[arg(last = true, value_name = "CMD", requires = "exec")]
    command: Vec<String>,
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 86_400.0 => Ok(v),
        _ => Err(format!(
            "expected seconds, more than 0 and at most 86400; got '{s}'"
        )),
    }
}

/// The environment variable that gives the access token (to us, and to `--exec`).
const TOKEN_ENV: &str = "HIL_SOCKETCAND_TOKEN";

/// The access token's file, removed when dropped.
struct TokenFile(PathBuf);

impl TokenFile {
    /// Writes `token` to `<socket dir>/socketcand-<ip>-<port>.token`, mode 0600, in the
    /// directory private to this user ([`bench_can::virtual_bus::socket_dir`]).
    fn write(addr: SocketAddr, token: &str) -> CliResult<TokenFile> {
        let dir = bench_can::virtual_bus::socket_dir().map_err(open_failure)?;
        let path = dir.join(format!("socketcand-{}-{}.token", addr.ip(), addr.port()));
        // One left by a server that died: its port is ours now.
        let _ = std::fs::remove_file(&path);
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&path)
            .with_context(|| format!("writing the access token to {}", path.display()))
            .runtime()?;
        let file = TokenFile(path);
        writeln!(f, "{token}")
            .with_context(|| format!("writing the access token to {}", file.0.display()))
            .runtime()?;
        Ok(file)
    }
}

impl Drop for TokenFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Who may open the channel: `--allow-any-local-user`, else `$HIL_SOCKETCAND_TOKEN`
/// (invalid input if unusable), else a random token.
fn access(args: &Args) -> CliResult<Access> {
    if args.allow_any_local_user {
        return Ok(Access::Anyone);
    }
    let given = std::env::var(TOKEN_ENV).ok().filter(|t| !t.is_empty());
    match given {
        Some(t) => Access::token(&t).map_err(|e| Failure {
            exit: Exit::Input,
            error: anyhow!("${TOKEN_ENV}: {e}"),
        }),
        None => Access::random().runtime(),
    }
}

fn start_child(
    argv: &[String],
    addr: SocketAddr,
    channel: &str,
    access: &Access,
) -> CliResult<Child> {
    let argv: Vec<String> = argv
        .iter()
        .map(|a| {
            a.replace("{host}", &addr.ip().to_string())
                .replace("{port}", &addr.port().to_string())
                .replace("{channel}", channel)
        })
        .collect();
    let mut cmd = Command::new(&argv[0]);
    cmd.args(&argv[1..]);
    if let Access::Token(t) = access {
        cmd.env(TOKEN_ENV, t);
    }
    // SAFETY: prctl and getppid are async-signal-safe; nothing else runs between fork
    // and exec.
    unsafe {
        cmd.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let child = cmd.spawn().map_err(|e| Failure {
        exit: Exit::ControllerFault,
        error: anyhow!("--exec: cannot start `{}`: {e}", argv.join(" ")),
    })?;
    eprintln!(
        "hil bus socketcand: started `{}` (pid {})",
        argv.join(" "),
        child.id()
    );
    Ok(child)
}

fn describe(s: ExitStatus) -> String {
    match (s.code(), s.signal()) {
        (Some(c), _) => format!("exited with status {c}"),
        (None, Some(sig)) => format!("was killed by signal {sig}"),
        _ => "ended".into(),
    }
}

/// SIGTERM, a grace period, SIGKILL; reaps it.
fn stop_child(child: &mut Child) -> Option<ExitStatus> {
    if let Ok(Some(s)) = child.try_wait() {
        return Some(s);
    }
    // SAFETY: kill(2) on our own child's pid, which has not been reaped yet.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let deadline = Instant::now() + CHILD_GRACE;
    while Instant::now() < deadline {
        if let Ok(Some(s)) = child.try_wait() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    child.wait().ok()
}

/// Serves until SIGINT/SIGTERM (or until the `--exec` command exits), printing client
/// events to stderr.
pub fn run(args: Args) -> CliResult {
    let stop = Stop::install()
        .context("installing signal handlers")
        .internal()?;
    let spec = BusSpec::parse(&args.bus).map_err(open_failure)?;
    let channel = args
        .channel
        .clone()
        .unwrap_or_else(|| interface_name(&args.bus).to_string());
    // The bus must be there now: a server whose clients all fail later helps nobody.
    drop(super::open(&args.bus)?);
    let access = access(&args)?;
    let config = ServerConfig {
        max_clients: args.max_clients as usize,
        idle_timeout: Duration::from_secs_f64(args.idle_timeout),
        ..ServerConfig::new(&channel, access.clone())
    };
    let server = Server::bind(args.listen, config).map_err(|e| {
        let exit = match e {
            SocketcandError::BadChannel { .. } => Exit::Input,
            _ => Exit::Runtime,
        };
        Failure {
            exit,
            error: e.into(),
        }
    })?;
    let addr = server.local_addr();
    let token_file = match &access {
        Access::Token(t) => Some(TokenFile::write(addr, t)?),
        Access::Anyone => None,
    };
    match (&access, addr.ip().is_loopback()) {
        (Access::Anyone, true) => eprintln!(
            "hil bus socketcand: warning: --allow-any-local-user: every user of this machine \
             can send frames on {} (an E-stop request, valve commands) and read its traffic \
             through {addr}",
            args.bus
        ),
        (Access::Anyone, false) => eprintln!(
            "hil bus socketcand: warning: --allow-any-local-user on {addr}, not loopback: \
             whoever reaches this port can send frames on {} and read its traffic",
            args.bus
        ),
        (Access::Token(_), false) => eprintln!(
            "hil bus socketcand: warning: listening on {addr}, not loopback: the access token \
             crosses the network in clear text; whoever reaches this port and sees it can \
             send frames on {}",
            args.bus
        ),
        (Access::Token(_), true) => {}
    }
    let bus = spec.to_string();
    let open = Arc::new(move || -> Result<Box<dyn bench_can::CanBus>, OpenError> {
        bench_can::open(&bus)
    });
    // The bus failing under a client means the bus is gone (its broker stopped, the
    // interface went down): serving on would leave an --exec command waiting for ever.
    let bus_gone = Arc::new(AtomicBool::new(false));
    let events = {
        let bus_gone = Arc::clone(&bus_gone);
        Arc::new(move |e: Event| {
            if e.kind == EventKind::BusError {
                bus_gone.store(true, Ordering::Relaxed);
            }
            eprintln!("hil bus socketcand: {e}");
        })
    };
    let running = server.spawn(open, events).runtime()?;
    let how = match &token_file {
        Some(f) => format!(
            "clients open '{channel} TOKEN' with the access token in {} (${TOKEN_ENV} of \
             --exec)",
            f.0.display()
        ),
        None => format!("clients open '{channel}'"),
    };
    eprintln!(
        "hil bus socketcand: serving {} as channel '{channel}' on {addr} (socketcand raw mode), \
         at most {} clients at once, each to open the channel within {} s; {how}; stop with Ctrl-C",
        args.bus, args.max_clients, args.idle_timeout
    );
    let mut child = match args.command.as_slice() {
        [] => None,
        argv => match start_child(argv, addr, &channel, &access) {
            Ok(c) => Some(c),
            Err(f) => {
                running.stop();
                return Err(f);
            }
        },
    };
    let mut ended: Option<ExitStatus> = None;
    while !stop.requested() && !bus_gone.load(Ordering::Relaxed) {
        if let Some(c) = child.as_mut() {
            match c.try_wait() {
                Ok(Some(s)) => {
                    ended = Some(s);
                    break;
                }
                Ok(None) => {}
                Err(e) => {
                    running.stop();
                    return Err(anyhow!("waiting for the --exec command: {e}")).runtime();
                }
            }
        }
        std::thread::sleep(POLL);
    }
    let stats = running.stop();
    eprintln!(
        "hil bus socketcand: stopped: {} clients, {} refused, {} frames to the bus, {} to clients, \
         {} malformed, {} dropped",
        stats.clients,
        stats.refused,
        stats.frames_to_bus,
        stats.frames_to_clients,
        stats.malformed,
        stats.dropped
    );
    let gone = || {
        Err(anyhow!(
            "{}: the bus failed under a client (see above): stopped serving",
            args.bus
        ))
        .runtime()
    };
    let Some(mut c) = child else {
        return if bus_gone.load(Ordering::Relaxed) {
            gone()
        } else {
            Ok(())
        };
    };
    let status = match ended {
        Some(s) => s,
        // Stopped by a signal or by the bus: the command goes too.
        None => {
            if let Some(s) = stop_child(&mut c) {
                eprintln!(
                    "hil bus socketcand: the --exec command {} (stopped by hil)",
                    describe(s)
                );
            }
            return if bus_gone.load(Ordering::Relaxed) {
                gone()
            } else {
                Ok(())
            };
        }
    };
    eprintln!(
        "hil bus socketcand: the --exec command {}",
        describe(status)
    );
    if status.success() {
        Ok(())
    } else {
        Err(Failure {
            exit: Exit::ControllerFault,
            error: anyhow!("the --exec command {}", describe(status)),
        })
    }
}
