//! Receive filters with SocketCAN's semantics.
//!
//! A filter `(id, mask)` matches a frame when `frame_id & mask == id & mask`, where both
//! words include the EFF and RTR flag bits, exactly as `CAN_RAW_FILTER` compares them.
//! An inverted filter (`CAN_INV_FILTER` in the id) matches when that comparison fails.
//! A frame is received when any filter matches. Error frames bypass the filters and are
//! received only when their class is in the error mask (`CAN_RAW_ERR_FILTER`).
//!
//! The virtual bus applies these in the broker, per participant, so a participant that
//! filters does not pay for frames it does not want, as with the kernel.

use crate::frame::{self, CanAnyFrame, EFF_FLAG, ERR_FLAG, RTR_FLAG};

/// `CAN_INV_FILTER`: the filter matches when the comparison fails.
pub const INV_FILTER: u32 = 0x2000_0000;

/// One id/mask filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFilter {
    /// Id word to compare with (may carry EFF/RTR flags, and [`INV_FILTER`]).
    pub id: u32,
    /// Which bits of the id word to compare (may include EFF/RTR flags).
    pub mask: u32,
}

impl CanFilter {
    /// A filter matching `id` on the bits of `mask`.
    pub fn new(id: u32, mask: u32) -> Self {
        CanFilter {
            id: id & !INV_FILTER,
            mask,
        }
    }
    /// The inverse of [`CanFilter::new`].
    pub fn new_inverted(id: u32, mask: u32) -> Self {
        CanFilter {
            id: id | INV_FILTER,
            mask,
        }
    }
    /// Accepts every frame (SocketCAN's default filter).
    pub fn accept_all() -> Self {
        CanFilter { id: 0, mask: 0 }
    }
    /// Exactly one standard id, data and remote frames alike.
    pub fn standard(id: u16) -> Self {
        CanFilter::new(u32::from(id), frame::SFF_MASK | EFF_FLAG)
    }
    /// Exactly one extended id.
    pub fn extended(id: u32) -> Self {
        CanFilter::new(id | EFF_FLAG, frame::EFF_MASK | EFF_FLAG)
    }
    /// Whether this filter is inverted.
    pub fn is_inverted(&self) -> bool {
        self.id & INV_FILTER != 0
    }
    /// Whether a (non-error) frame's id word passes this filter.
    pub fn matches_word(&self, word: u32) -> bool {
        let cmp_mask = self.mask & !ERR_FLAG;
        let hit = (word & cmp_mask) == (self.id & !INV_FILTER & cmp_mask);
        hit != self.is_inverted()
    }
}

impl From<CanFilter> for socketcan::CanFilter {
    fn from(f: CanFilter) -> Self {
        if f.is_inverted() {
            socketcan::CanFilter::new_inverted(f.id & !INV_FILTER, f.mask)
        } else {
            socketcan::CanFilter::new(f.id, f.mask)
        }
    }
}

/// A participant's receive settings: filters, error mask, own messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FilterSet {
    /// OR-ed filters; empty receives nothing.
    pub filters: Vec<CanFilter>,
    /// Error classes to receive (0: none).
    pub error_mask: u32,
}

impl Default for FilterSet {
    fn default() -> Self {
        FilterSet {
            filters: vec![CanFilter::accept_all()],
            error_mask: 0,
        }
    }
}

impl FilterSet {
    /// Whether a frame passes.
    pub fn accepts(&self, frame: &CanAnyFrame) -> bool {
        let word = frame::id_word(frame);
        if word & ERR_FLAG != 0 {
            return word & self.error_mask & frame::EFF_MASK != 0;
        }
        // The kernel compares remote frames with their RTR flag set in the word.
        let word = word & (frame::EFF_MASK | EFF_FLAG | RTR_FLAG);
        self.filters.iter().any(|f| f.matches_word(word))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::build;

    #[test]
    fn socketcan_filter_semantics() {
        let std123 = build(0x123, &[1], false, 0).unwrap();
        let ext123 = build(0x123 | EFF_FLAG, &[1], false, 0).unwrap();
        let rtr123 = build(0x123 | RTR_FLAG, &[], false, 0).unwrap();
        let only = FilterSet {
            filters: vec![CanFilter::standard(0x123)],
            error_mask: 0,
        };
        assert!(only.accepts(&std123));
        assert!(only.accepts(&rtr123));
        assert!(!only.accepts(&ext123), "EFF bit is compared");
        let data_only = FilterSet {
            filters: vec![CanFilter::new(0x123, frame::SFF_MASK | EFF_FLAG | RTR_FLAG)],
            error_mask: 0,
        };
        assert!(!data_only.accepts(&rtr123));
        let inv = FilterSet {
            filters: vec![CanFilter::new_inverted(0x120, 0x7F0)],
            error_mask: 0,
        };
        assert!(!inv.accepts(&std123));
        assert!(inv.accepts(&build(0x200, &[], false, 0).unwrap()));
        let none = FilterSet {
            filters: vec![],
            error_mask: 0,
        };
        assert!(!none.accepts(&std123));
        assert!(FilterSet::default().accepts(&ext123));
    }

    #[test]
    fn error_frames_need_the_error_mask() {
        let err = build(ERR_FLAG | 0x40, &[0; 8], false, 0).unwrap();
        assert!(!FilterSet::default().accepts(&err));
        let with = FilterSet {
            error_mask: 0x40,
            ..FilterSet::default()
        };
        assert!(with.accepts(&err));
    }
}
