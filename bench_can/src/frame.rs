//! Frame types and their SocketCAN byte layout.
//!
//! The frame types are the `socketcan` crate's, so a frame read from a kernel socket
//! and one read from the virtual bus are the same Rust value. The virtual bus carries
//! frames between processes in exactly the kernel's `struct can_frame` (16 bytes) and
//! `struct canfd_frame` (72 bytes) layouts, so a tool written against SocketCAN's ABI
//! reads them unchanged; [`to_raw_bytes`] and [`from_raw_bytes`] convert, and the latter
//! validates every field because those bytes may come from another process.

use thiserror::Error;

pub use socketcan::{
    CanAnyFrame, CanDataFrame, CanErrorFrame, CanFdFrame, CanFrame, CanRemoteFrame, EmbeddedFrame,
    ExtendedId, Frame, Id, StandardId,
};

/// Size of the kernel's `struct can_frame`.
pub const CAN_MTU: usize = 16;
/// Size of the kernel's `struct canfd_frame`.
pub const CANFD_MTU: usize = 72;

/// `CAN_EFF_FLAG`: the id word holds a 29-bit extended id.
pub const EFF_FLAG: u32 = 0x8000_0000;
/// `CAN_RTR_FLAG`: remote transmission request.
pub const RTR_FLAG: u32 = 0x4000_0000;
/// `CAN_ERR_FLAG`: error frame.
pub const ERR_FLAG: u32 = 0x2000_0000;
/// Mask of a standard (11-bit) id.
pub const SFF_MASK: u32 = 0x0000_07FF;
/// Mask of an extended (29-bit) id.
pub const EFF_MASK: u32 = 0x1FFF_FFFF;

/// What is wrong with bytes that claim to be a SocketCAN frame.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum RawFrameError {
    /// Neither `CAN_MTU` nor `CANFD_MTU` bytes.
    #[error("frame of {0} bytes: a SocketCAN frame is 16 (can_frame) or 72 (canfd_frame) bytes")]
    BadLength(usize),
    /// A classical frame's length field above 8.
    #[error("classical frame with length {0}: at most 8 data bytes")]
    ClassicLength(u8),
    /// An FD frame's length that is not one of the FD lengths.
    #[error("CAN FD frame with length {0}: valid lengths are 0-8, 12, 16, 20, 24, 32, 48, 64")]
    FdLength(u8),
    /// A standard id with bits above 11 set, or flags that make no sense.
    #[error("id word {0:#010x} is not a valid CAN id")]
    BadId(u32),
    /// A remote or error flag on an FD frame.
    #[error("CAN FD frames have no remote or error form (id word {0:#010x})")]
    FdFlags(u32),
}

/// Whether an FD payload length is one the DLC can encode.
pub fn is_valid_fd_len(len: usize) -> bool {
    matches!(len, 0..=8 | 12 | 16 | 20 | 24 | 32 | 48 | 64)
}

/// The frame's id word with SocketCAN flags (EFF/RTR/ERR).
pub fn id_word(frame: &CanAnyFrame) -> u32 {
    match frame {
        CanAnyFrame::Normal(f) => f.id_word(),
        CanAnyFrame::Remote(f) => f.id_word(),
        CanAnyFrame::Error(f) => f.id_word(),
        CanAnyFrame::Fd(f) => f.id_word(),
    }
}

/// The frame's raw id, without flags.
pub fn raw_id(frame: &CanAnyFrame) -> u32 {
    let w = id_word(frame);
    if w & EFF_FLAG != 0 {
        w & EFF_MASK
    } else {
        w & SFF_MASK
    }
}

/// Whether the id is 29-bit.
pub fn is_extended(frame: &CanAnyFrame) -> bool {
    id_word(frame) & EFF_FLAG != 0
}

/// The payload (empty for remote frames).
pub fn payload(frame: &CanAnyFrame) -> &[u8] {
    match frame {
        CanAnyFrame::Normal(f) => f.data(),
        CanAnyFrame::Remote(_) => &[],
        CanAnyFrame::Error(f) => f.data(),
        CanAnyFrame::Fd(f) => f.data(),
    }
}

/// The length field: payload length, or the requested length of a remote frame.
pub fn len_field(frame: &CanAnyFrame) -> usize {
    match frame {
        CanAnyFrame::Normal(f) => f.dlc(),
        CanAnyFrame::Remote(f) => f.dlc(),
        CanAnyFrame::Error(f) => f.dlc(),
        CanAnyFrame::Fd(f) => f.len(),
    }
}

/// Builds a frame from an id word with SocketCAN flags and a payload, checking
/// everything. `fd` selects a CAN FD frame, `fd_flags` its BRS (bit 0) and ESI (bit 1).
pub fn build(
    id_word: u32,
    data: &[u8],
    fd: bool,
    fd_flags: u8,
) -> Result<CanAnyFrame, RawFrameError> {
    if !fd && id_word & ERR_FLAG != 0 {
        // Error frames carry an error class, not an identifier.
        if data.len() > 8 {
            return Err(RawFrameError::ClassicLength(data.len() as u8));
        }
        let f = CanErrorFrame::new_error(id_word & EFF_MASK, data)
            .map_err(|_| RawFrameError::BadId(id_word))?;
        return Ok(CanAnyFrame::Error(f));
    }
    let extended = id_word & EFF_FLAG != 0;
    let id = if extended {
        id_word & EFF_MASK
    } else {
        id_word & !(EFF_FLAG | RTR_FLAG | ERR_FLAG)
    };
    if !extended && id > SFF_MASK {
        return Err(RawFrameError::BadId(id_word));
    }
    let hal_id: Id = if extended {
        ExtendedId::new(id)
            .ok_or(RawFrameError::BadId(id_word))?
            .into()
    } else {
        StandardId::new(id as u16)
            .ok_or(RawFrameError::BadId(id_word))?
            .into()
    };
    if fd {
        if id_word & (RTR_FLAG | ERR_FLAG) != 0 {
            return Err(RawFrameError::FdFlags(id_word));
        }
        if !is_valid_fd_len(data.len()) {
            return Err(RawFrameError::FdLength(data.len() as u8));
        }
        let mut flags = socketcan::id::FdFlags::empty();
        if fd_flags & 1 != 0 {
            flags |= socketcan::id::FdFlags::BRS;
        }
        if fd_flags & 2 != 0 {
            flags |= socketcan::id::FdFlags::ESI;
        }
        let f = CanFdFrame::with_flags(hal_id, data, flags)
            .ok_or(RawFrameError::FdLength(data.len() as u8))?;
        return Ok(CanAnyFrame::Fd(f));
    }
    if data.len() > 8 {
        return Err(RawFrameError::ClassicLength(data.len() as u8));
    }
    if id_word & RTR_FLAG != 0 {
        let f = CanRemoteFrame::new_remote(hal_id, data.len())
            .ok_or(RawFrameError::ClassicLength(data.len() as u8))?;
        return Ok(CanAnyFrame::Remote(f));
    }
    let f =
        CanDataFrame::new(hal_id, data).ok_or(RawFrameError::ClassicLength(data.len() as u8))?;
    Ok(CanAnyFrame::Normal(f))
}

/// Writes the frame in the kernel's layout into `out` and returns the number of bytes
/// used (16 or 72). Integers are in native byte order, as the kernel uses them.
pub fn to_raw_bytes(frame: &CanAnyFrame, out: &mut [u8; CANFD_MTU]) -> usize {
    out.fill(0);
    out[0..4].copy_from_slice(&id_word(frame).to_ne_bytes());
    match frame {
        CanAnyFrame::Fd(f) => {
            out[4] = f.len() as u8;
            out[5] = (f.flags() & !socketcan::id::FdFlags::FDF).bits();
            out[8..8 + f.len()].copy_from_slice(f.data());
            CANFD_MTU
        }
        _ => {
            let len = len_field(frame);
            out[4] = len as u8;
            let data = payload(frame);
            out[8..8 + data.len()].copy_from_slice(data);
            CAN_MTU
        }
    }
}

/// Parses and validates a frame in the kernel's layout (16 or 72 bytes).
pub fn from_raw_bytes(bytes: &[u8]) -> Result<CanAnyFrame, RawFrameError> {
    let fd = match bytes.len() {
        CAN_MTU => false,
        CANFD_MTU => true,
        n => return Err(RawFrameError::BadLength(n)),
    };
    let word = u32::from_ne_bytes(bytes[0..4].try_into().expect("4 bytes"));
    let len = bytes[4];
    if fd {
        if !is_valid_fd_len(len as usize) {
            return Err(RawFrameError::FdLength(len));
        }
        build(word, &bytes[8..8 + len as usize], true, bytes[5])
    } else {
        if len > 8 {
            return Err(RawFrameError::ClassicLength(len));
        }
        if word & RTR_FLAG != 0 && word & ERR_FLAG == 0 {
            // A remote frame carries a length but no data.
            return build(word, &[0u8; 8][..len as usize], false, 0);
        }
        build(word, &bytes[8..8 + len as usize], false, 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roundtrip(frame: CanAnyFrame) {
        let mut buf = [0u8; CANFD_MTU];
        let n = to_raw_bytes(&frame, &mut buf);
        assert_eq!(from_raw_bytes(&buf[..n]).unwrap(), frame);
    }

    #[test]
    fn raw_layout_roundtrips_every_kind() {
        roundtrip(build(0x123, &[1, 2, 3], false, 0).unwrap());
        roundtrip(build(0x1234_5678 | EFF_FLAG, &[9; 8], false, 0).unwrap());
        roundtrip(build(0x7FF | RTR_FLAG, &[0; 4], false, 0).unwrap());
        roundtrip(build(0x10 | EFF_FLAG, &[0xAA; 64], true, 1).unwrap());
        roundtrip(build(0x20, &[0x55; 12], true, 3).unwrap());
    }

    #[test]
    fn raw_layout_matches_kernel_struct() {
        let f = build(0x123, &[0xDE, 0xAD], false, 0).unwrap();
        let mut buf = [0u8; CANFD_MTU];
        assert_eq!(
            to_raw_bytes(&f, &mut buf),
            std::mem::size_of::<libc::can_frame>()
        );
        assert_eq!(&buf[0..4], &0x123u32.to_ne_bytes());
        assert_eq!(buf[4], 2);
        assert_eq!(&buf[8..10], &[0xDE, 0xAD]);
        assert_eq!(CANFD_MTU, std::mem::size_of::<libc::canfd_frame>());
    }

    #[test]
    fn invalid_raw_bytes_are_refused() {
        assert_eq!(from_raw_bytes(&[0; 3]), Err(RawFrameError::BadLength(3)));
        let mut b = [0u8; CAN_MTU];
        b[4] = 9;
        assert_eq!(from_raw_bytes(&b), Err(RawFrameError::ClassicLength(9)));
        let mut b = [0u8; CAN_MTU];
        b[0..4].copy_from_slice(&0x800u32.to_ne_bytes());
        assert!(matches!(from_raw_bytes(&b), Err(RawFrameError::BadId(_))));
        let mut b = [0u8; CANFD_MTU];
        b[4] = 13;
        assert_eq!(from_raw_bytes(&b), Err(RawFrameError::FdLength(13)));
    }
}
