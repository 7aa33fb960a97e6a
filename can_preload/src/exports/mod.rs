//! The C symbols a preloaded program calls instead of the C library's.
//!
//! Each one asks the descriptor table whether the descriptor is a CAN socket; if not, it
//! calls the C library's function ([`crate::real`]) with the same arguments and nothing
//! else happens. Not compiled into the unit tests: a test binary that exported `read`
//! would interpose on itself.

mod fds;
mod io;
mod socket;

use std::ffi::c_int;

use crate::bus::Errno;

fn set_errno(e: Errno) {
    // SAFETY: the calling thread's errno.
    unsafe { *libc::__errno_location() = e };
}

/// A result as C returns it: the value, or -1 with errno.
fn int(r: Result<c_int, Errno>) -> c_int {
    r.unwrap_or_else(|e| {
        set_errno(e);
        -1
    })
}

/// A byte count as C returns it: the count, or -1 with errno.
fn size(r: Result<usize, Errno>) -> libc::ssize_t {
    match r {
        Ok(n) => n as libc::ssize_t,
        Err(e) => {
            set_errno(e);
            -1
        }
    }
}

/// Runs at load (`.init_array`): adopts the CAN sockets a program inherited across
/// `exec` from a parent that ran under the library.
extern "C" fn init() {
    if let crate::Mapping::On(map) = crate::mapping() {
        fds::adopt_inherited(map);
    }
}

#[used]
#[unsafe(link_section = ".init_array")]
static INIT: extern "C" fn() = init;
