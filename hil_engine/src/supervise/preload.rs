//! Starting a controller under the CAN preload library (`can_preload`, docs/preload.md).
//!
//! A scenario whose `[controller.preload]` names the interface the controller opens gets
//! it started with `LD_PRELOAD` = the library and `HIL_CAN_MAP` = that interface on this
//! run's virtual bus: an unmodified SocketCAN program then joins the run as it would
//! join `vcan0` on a bench PC. Two things are checked before the spawn, because after it
//! they would only show as a controller that never answers: the library is there, and the
//! program is dynamically linked (the dynamic loader is what honours `LD_PRELOAD`; a
//! static binary would open a kernel CAN socket and fail with EAFNOSUPPORT, or reach a
//! real interface of the same name).

use std::path::{Path, PathBuf};

use object::elf::{FileHeader32, FileHeader64, PT_INTERP};
use object::read::elf::{FileHeader, ProgramHeader};

use super::SuperviseError;

/// The environment variable that names the library explicitly.
pub const LIBRARY_ENV: &str = "HIL_CAN_PRELOAD";
/// The library's file name.
pub const LIBRARY_FILE: &str = "libhil_can_preload.so";

/// The library: `$HIL_CAN_PRELOAD`, else beside this program (`target/<profile>/`, or an
/// install's `bin/`), where a test build keeps it in `deps/`, else one directory up
/// (a test or bench binary in `deps/` itself).
pub fn library() -> Result<PathBuf, SuperviseError> {
    if let Some(p) = std::env::var_os(LIBRARY_ENV) {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(SuperviseError::Preload(format!(
                "${LIBRARY_ENV} = {} is not a file",
                p.display()
            )))
        };
    }
    let exe = std::env::current_exe().map_err(|e| {
        SuperviseError::Preload(format!("cannot find this program's directory: {e}"))
    })?;
    let dir = exe.parent().unwrap_or(Path::new("."));
    let candidates = [
        dir.join("deps").join(LIBRARY_FILE),
        dir.join(LIBRARY_FILE),
        dir.parent().unwrap_or(dir).join(LIBRARY_FILE),
    ];
    candidates
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .ok_or_else(|| {
            SuperviseError::Preload(format!(
                "the preload library {LIBRARY_FILE} is not beside {} (nor in its deps/): build it \
             (`cargo build -p can_preload`, part of every workspace build) or set ${LIBRARY_ENV}",
                exe.display()
            ))
        })
}

/// The environment a controller under the library gets: `LD_PRELOAD` (the library, before
/// any the scenario set) and `HIL_CAN_MAP` (`interface` on `bus`, a `virtual:NAME` bus).
pub fn environment(
    library: &Path,
    interface: &str,
    bus: &str,
    env: &std::collections::BTreeMap<String, String>,
) -> Result<Vec<(String, String)>, SuperviseError> {
    if !bus.starts_with("virtual:") {
        return Err(SuperviseError::Preload(format!(
            "[controller.preload] joins the run's virtual bus, and this run's bus is {bus}: \
             run it on the virtual bus (no --bus), or drop [controller.preload] for a kernel \
             interface"
        )));
    }
    let lib = library.display().to_string();
    let preload = match env.get("LD_PRELOAD") {
        Some(theirs) if !theirs.is_empty() => format!("{lib}:{theirs}"),
        _ => lib,
    };
    Ok(vec![
        ("LD_PRELOAD".into(), preload),
        ("HIL_CAN_MAP".into(), format!("{interface}={bus}")),
    ])
}

/// Refuses a program the library cannot reach: a statically linked ELF (no `PT_INTERP`),
/// also behind one `#!` line. `program` is argv\[0\], found as `exec` would (a path
/// relative to `cwd`, or on `PATH`). Programs it cannot read are left to the spawn's error.
pub fn check_program(program: &str, cwd: Option<&Path>) -> Result<(), SuperviseError> {
    let Some(path) = resolve(program, cwd) else {
        return Ok(());
    };
    let Ok(bytes) = read_head(&path) else {
        return Ok(());
    };
    if let Some(line) = bytes.strip_prefix(b"#!") {
        let line =
            String::from_utf8_lossy(line.split(|&b| b == b'\n').next().unwrap_or(&[])).into_owned();
        let interp = line
            .split_whitespace()
            .next()
            .unwrap_or_default()
            .to_string();
        let Ok(ib) = read_head(Path::new(&interp)) else {
            return Ok(());
        };
        return check_elf(
            &ib,
            &format!("{} (the interpreter of {})", interp, path.display()),
        );
    }
    check_elf(&bytes, &path.display().to_string())
}

fn check_elf(bytes: &[u8], what: &str) -> Result<(), SuperviseError> {
    let dynamic = match object::FileKind::parse(bytes) {
        Ok(object::FileKind::Elf64) => has_interp::<FileHeader64<object::Endianness>>(bytes),
        Ok(object::FileKind::Elf32) => has_interp::<FileHeader32<object::Endianness>>(bytes),
        // Not an ELF file: nothing to say here.
        _ => return Ok(()),
    };
    match dynamic {
        Some(false) => Err(SuperviseError::Preload(format!(
            "{what} is statically linked (no ELF interpreter): LD_PRELOAD cannot reach its \
             CAN sockets. Link it dynamically, or run it on a kernel with CAN (socketcan:vcan0, \
             the microVM)"
        ))),
        _ => Ok(()),
    }
}

/// Whether the ELF has an interpreter (`None`: its headers do not parse).
fn has_interp<H: FileHeader<Endian = object::Endianness>>(bytes: &[u8]) -> Option<bool> {
    let h = H::parse(bytes).ok()?;
    let endian = h.endian().ok()?;
    let phdrs = h.program_headers(endian, bytes).ok()?;
    Some(phdrs.iter().any(|p| p.p_type(endian) == PT_INTERP))
}

/// The first 64 KiB of a file: the ELF and program headers are at its start.
fn read_head(path: &Path) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    let mut buf = Vec::new();
    std::fs::File::open(path)?
        .take(64 * 1024)
        .read_to_end(&mut buf)?;
    Ok(buf)
}

fn resolve(program: &str, cwd: Option<&Path>) -> Option<PathBuf> {
    if program.contains('/') {
        let p = Path::new(program);
        return Some(match cwd {
            Some(c) if p.is_relative() => c.join(p),
            _ => p.to_path_buf(),
        });
    }
    std::env::split_paths(&std::env::var_os("PATH")?)
        .map(|d| d.join(program))
        .find(|p| p.is_file())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// This test binary is dynamically linked (cargo's default on Linux): accepted. A
    /// static ELF — the same header with its `PT_INTERP` turned into `PT_NULL` — is
    /// refused by name; a script is judged by its interpreter; non-ELF files pass on.
    #[test]
    fn static_binaries_are_refused_dynamic_ones_and_scripts_pass() {
        let me = std::env::current_exe().unwrap();
        check_program(me.to_str().unwrap(), None).unwrap();
        let mut bytes = read_head(&me).unwrap();
        let endian = object::Endianness::Little;
        let h = FileHeader64::<object::Endianness>::parse(&bytes[..]).unwrap();
        let (phoff, phnum, phentsize) = (
            h.e_phoff.get(endian) as usize,
            h.e_phnum.get(endian) as usize,
            h.e_phentsize.get(endian) as usize,
        );
        let mut changed = 0;
        for i in 0..phnum {
            let at = phoff + i * phentsize;
            let ty = u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap());
            if ty == PT_INTERP.0 {
                bytes[at..at + 4].copy_from_slice(&0u32.to_le_bytes());
                changed += 1;
            }
        }
        assert_eq!(
            changed, 1,
            "a dynamically linked test binary has one PT_INTERP"
        );
        let dir = tempfile::tempdir().unwrap();
        let fake = dir.path().join("static-ctrl");
        std::fs::write(&fake, &bytes).unwrap();
        let e = check_program(fake.to_str().unwrap(), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("static-ctrl is statically linked"), "{e}");
        let script = dir.path().join("ctrl.sh");
        std::fs::write(&script, format!("#!{} --flag\n", fake.display())).unwrap();
        let e = check_program(script.to_str().unwrap(), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("(the interpreter of"), "{e}");
        std::fs::write(&script, "#!/bin/sh\necho\n").unwrap();
        check_program(script.to_str().unwrap(), None).unwrap();
        check_program("no-such-program-anywhere", None).unwrap();
    }

    #[test]
    fn the_environment_maps_the_interface_to_the_run_bus_and_keeps_other_preloads() {
        let lib = Path::new("/x/libhil_can_preload.so");
        let mut env = std::collections::BTreeMap::new();
        let v = environment(lib, "can0", "virtual:hil-run-1-0", &env).unwrap();
        assert_eq!(
            v[0],
            ("LD_PRELOAD".into(), "/x/libhil_can_preload.so".into())
        );
        assert_eq!(
            v[1],
            ("HIL_CAN_MAP".into(), "can0=virtual:hil-run-1-0".into())
        );
        env.insert("LD_PRELOAD".into(), "/y/other.so".into());
        let v = environment(lib, "can0", "virtual:b", &env).unwrap();
        assert_eq!(v[0].1, "/x/libhil_can_preload.so:/y/other.so");
        let e = environment(lib, "vcan0", "socketcan:vcan0", &env).unwrap_err();
        assert!(
            e.to_string().contains("this run's bus is socketcan:vcan0"),
            "{e}"
        );
    }
}
