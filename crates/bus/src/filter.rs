//! Receive filters with SocketCAN's semantics.

use crate::frame::{EFF_FLAG, EFF_MASK, Frame, RTR_FLAG, SFF_MASK};

/// An identifier/mask receive filter, matched the way the kernel's `CAN_RAW_FILTER` matches.
///
/// A frame passes when `frame.id_word() & mask == id & mask`, where the id word carries the
/// `EFF_FLAG` and `RTR_FLAG` bits (see [`Frame::id_word`]). A bus with a list of filters passes a
/// frame that matches any of them; an empty list passes nothing; a bus whose filters were never
/// set passes everything.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Filter {
    /// Identifier and flag bits to compare.
    pub id: u32,
    /// Which bits of the id word to compare.
    pub mask: u32,
}

impl Filter {
    /// A filter that passes every frame.
    pub const ACCEPT_ALL: Filter = Filter { id: 0, mask: 0 };

    /// A raw id/mask pair, exactly as SocketCAN takes it.
    pub const fn new(id: u32, mask: u32) -> Filter {
        Filter { id, mask }
    }

    /// Data frames with exactly this 11-bit identifier (bits above 11 are ignored).
    pub const fn standard(id: u16) -> Filter {
        Filter::standard_masked(id, SFF_MASK as u16)
    }

    /// Data frames with an 11-bit identifier whose `mask` bits equal those of `id`.
    ///
    /// `Filter::standard_masked(0x180, 0x780)` passes 0x180..=0x1FF (every TPDO1).
    pub const fn standard_masked(id: u16, mask: u16) -> Filter {
        Filter {
            id: id as u32 & SFF_MASK,
            mask: (mask as u32 & SFF_MASK) | EFF_FLAG | RTR_FLAG,
        }
    }

    /// Data frames with exactly this 29-bit identifier (bits above 29 are ignored).
    pub const fn extended(id: u32) -> Filter {
        Filter {
            id: (id & EFF_MASK) | EFF_FLAG,
            mask: EFF_MASK | EFF_FLAG | RTR_FLAG,
        }
    }

    /// Whether `frame` passes this filter.
    pub fn matches(&self, frame: &Frame) -> bool {
        frame.id_word() & self.mask == self.id & self.mask
    }

    /// Whether `frame` passes a list of filters (`None`: filters never set, everything passes).
    pub fn list_matches(filters: Option<&[Filter]>, frame: &Frame) -> bool {
        match filters {
            None => true,
            Some(filters) => filters.iter().any(|filter| filter.matches(frame)),
        }
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use embedded_can::{ExtendedId, Frame as _, StandardId};

    fn std_frame(id: u16) -> Frame {
        Frame::new(StandardId::new(id).unwrap(), &[1]).unwrap()
    }

    #[test]
    fn standard_filter_is_exact_and_rejects_remote_and_extended() {
        let filter = Filter::standard(0x181);
        assert!(filter.matches(&std_frame(0x181)));
        assert!(!filter.matches(&std_frame(0x182)));
        assert!(!filter.matches(&Frame::new_remote(StandardId::new(0x181).unwrap(), 0).unwrap()));
        assert!(!filter.matches(&Frame::new(ExtendedId::new(0x181).unwrap(), &[]).unwrap()));
    }

    #[test]
    fn masked_filter_passes_a_range() {
        let filter = Filter::standard_masked(0x180, 0x780);
        assert!((0x180..=0x1FF).all(|id| filter.matches(&std_frame(id))));
        assert!(!filter.matches(&std_frame(0x17F)));
        assert!(!filter.matches(&std_frame(0x200)));
    }

    #[test]
    fn extended_filter() {
        let filter = Filter::extended(0x1234_5678);
        let frame = Frame::new(ExtendedId::new(0x1234_5678).unwrap(), &[]).unwrap();
        assert!(filter.matches(&frame));
        assert!(!filter.matches(&std_frame(0x678)));
    }

    #[test]
    fn lists() {
        let frame = std_frame(0x700);
        assert!(Filter::list_matches(None, &frame));
        assert!(!Filter::list_matches(Some(&[]), &frame));
        assert!(Filter::list_matches(
            Some(&[Filter::standard(1), Filter::ACCEPT_ALL]),
            &frame
        ));
    }
}
