//! The CRC catalogue a binding names its algorithm from: every 8-, 16- and 32-bit
//! algorithm of the `crc` crate's catalogue (Greg Cook's reveng catalogue), by its
//! catalogue name (`CRC-8/SAE-J1850`, `CRC-16/IBM-3740`, ...), plus a few common aliases.
//! Generated from `crc-catalog` 2.5's list; names compare case-insensitively.
//!
//! Each entry is a built [`Crc`] engine in a `static`: its 256-entry table is computed at
//! compile time, once. (`Crc::new` at run time computes the table on every call, which
//! per frame of a bus cost more than the rest of the frame's encoding.)

use crc::Crc;

/// An algorithm of the catalogue, by width.
#[derive(Clone, Copy)]
pub enum CrcAlgorithm {
    /// 8 bits.
    W8(&'static Crc<u8>),
    /// 16 bits.
    W16(&'static Crc<u16>),
    /// 32 bits.
    W32(&'static Crc<u32>),
}

impl std::fmt::Debug for CrcAlgorithm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CrcAlgorithm::W8(c) => f.debug_tuple("W8").field(c.algorithm).finish(),
            CrcAlgorithm::W16(c) => f.debug_tuple("W16").field(c.algorithm).finish(),
            CrcAlgorithm::W32(c) => f.debug_tuple("W32").field(c.algorithm).finish(),
        }
    }
}

/// Aliases in common use, and the catalogue name each stands for.
const ALIASES: [(&str, &str); 6] = [
    ("CRC-16/CCITT-FALSE", "CRC-16/IBM-3740"),
    ("CRC-16/AUTOSAR", "CRC-16/IBM-3740"),
    ("CRC-16/CCITT", "CRC-16/KERMIT"),
    ("CRC-16/CCITT-TRUE", "CRC-16/KERMIT"),
    ("CRC-32", "CRC-32/ISO-HDLC"),
    ("CRC-8/H2F", "CRC-8/AUTOSAR"),
];

static W8: [(&str, Crc<u8>); 20] = [
    ("CRC-8/AUTOSAR", Crc::<u8>::new(&crc::CRC_8_AUTOSAR)),
    ("CRC-8/BLUETOOTH", Crc::<u8>::new(&crc::CRC_8_BLUETOOTH)),
    ("CRC-8/CDMA2000", Crc::<u8>::new(&crc::CRC_8_CDMA2000)),
    ("CRC-8/DARC", Crc::<u8>::new(&crc::CRC_8_DARC)),
    ("CRC-8/DVB-S2", Crc::<u8>::new(&crc::CRC_8_DVB_S2)),
    ("CRC-8/GSM-A", Crc::<u8>::new(&crc::CRC_8_GSM_A)),
    ("CRC-8/GSM-B", Crc::<u8>::new(&crc::CRC_8_GSM_B)),
    ("CRC-8/HITAG", Crc::<u8>::new(&crc::CRC_8_HITAG)),
    ("CRC-8/I-432-1", Crc::<u8>::new(&crc::CRC_8_I_432_1)),
    ("CRC-8/I-CODE", Crc::<u8>::new(&crc::CRC_8_I_CODE)),
    ("CRC-8/LTE", Crc::<u8>::new(&crc::CRC_8_LTE)),
    ("CRC-8/MAXIM-DOW", Crc::<u8>::new(&crc::CRC_8_MAXIM_DOW)),
    ("CRC-8/MIFARE-MAD", Crc::<u8>::new(&crc::CRC_8_MIFARE_MAD)),
    ("CRC-8/NRSC-5", Crc::<u8>::new(&crc::CRC_8_NRSC_5)),
    ("CRC-8/OPENSAFETY", Crc::<u8>::new(&crc::CRC_8_OPENSAFETY)),
    ("CRC-8/ROHC", Crc::<u8>::new(&crc::CRC_8_ROHC)),
    ("CRC-8/SAE-J1850", Crc::<u8>::new(&crc::CRC_8_SAE_J1850)),
    ("CRC-8/SMBUS", Crc::<u8>::new(&crc::CRC_8_SMBUS)),
    ("CRC-8/TECH-3250", Crc::<u8>::new(&crc::CRC_8_TECH_3250)),
    ("CRC-8/WCDMA", Crc::<u8>::new(&crc::CRC_8_WCDMA)),
];

static W16: [(&str, Crc<u16>); 31] = [
    ("CRC-16/ARC", Crc::<u16>::new(&crc::CRC_16_ARC)),
    ("CRC-16/CDMA2000", Crc::<u16>::new(&crc::CRC_16_CDMA2000)),
    ("CRC-16/CMS", Crc::<u16>::new(&crc::CRC_16_CMS)),
    ("CRC-16/DDS-110", Crc::<u16>::new(&crc::CRC_16_DDS_110)),
    ("CRC-16/DECT-R", Crc::<u16>::new(&crc::CRC_16_DECT_R)),
    ("CRC-16/DECT-X", Crc::<u16>::new(&crc::CRC_16_DECT_X)),
    ("CRC-16/DNP", Crc::<u16>::new(&crc::CRC_16_DNP)),
    ("CRC-16/EN-13757", Crc::<u16>::new(&crc::CRC_16_EN_13757)),
    ("CRC-16/GENIBUS", Crc::<u16>::new(&crc::CRC_16_GENIBUS)),
    ("CRC-16/GSM", Crc::<u16>::new(&crc::CRC_16_GSM)),
    ("CRC-16/IBM-3740", Crc::<u16>::new(&crc::CRC_16_IBM_3740)),
    ("CRC-16/IBM-SDLC", Crc::<u16>::new(&crc::CRC_16_IBM_SDLC)),
    (
        "CRC-16/ISO-IEC-14443-3-A",
        Crc::<u16>::new(&crc::CRC_16_ISO_IEC_14443_3_A),
    ),
    ("CRC-16/KERMIT", Crc::<u16>::new(&crc::CRC_16_KERMIT)),
    ("CRC-16/LJ1200", Crc::<u16>::new(&crc::CRC_16_LJ1200)),
    ("CRC-16/M17", Crc::<u16>::new(&crc::CRC_16_M17)),
    ("CRC-16/MAXIM-DOW", Crc::<u16>::new(&crc::CRC_16_MAXIM_DOW)),
    ("CRC-16/MCRF4XX", Crc::<u16>::new(&crc::CRC_16_MCRF4XX)),
    ("CRC-16/MODBUS", Crc::<u16>::new(&crc::CRC_16_MODBUS)),
    ("CRC-16/NRSC-5", Crc::<u16>::new(&crc::CRC_16_NRSC_5)),
    (
        "CRC-16/OPENSAFETY-A",
        Crc::<u16>::new(&crc::CRC_16_OPENSAFETY_A),
    ),
    (
        "CRC-16/OPENSAFETY-B",
        Crc::<u16>::new(&crc::CRC_16_OPENSAFETY_B),
    ),
    ("CRC-16/PROFIBUS", Crc::<u16>::new(&crc::CRC_16_PROFIBUS)),
    ("CRC-16/RIELLO", Crc::<u16>::new(&crc::CRC_16_RIELLO)),
    (
        "CRC-16/SPI-FUJITSU",
        Crc::<u16>::new(&crc::CRC_16_SPI_FUJITSU),
    ),
    ("CRC-16/T10-DIF", Crc::<u16>::new(&crc::CRC_16_T10_DIF)),
    ("CRC-16/TELEDISK", Crc::<u16>::new(&crc::CRC_16_TELEDISK)),
    ("CRC-16/TMS37157", Crc::<u16>::new(&crc::CRC_16_TMS37157)),
    ("CRC-16/UMTS", Crc::<u16>::new(&crc::CRC_16_UMTS)),
    ("CRC-16/USB", Crc::<u16>::new(&crc::CRC_16_USB)),
    ("CRC-16/XMODEM", Crc::<u16>::new(&crc::CRC_16_XMODEM)),
];

static W32: [(&str, Crc<u32>); 12] = [
    ("CRC-32/AIXM", Crc::<u32>::new(&crc::CRC_32_AIXM)),
    ("CRC-32/AUTOSAR", Crc::<u32>::new(&crc::CRC_32_AUTOSAR)),
    ("CRC-32/BASE91-D", Crc::<u32>::new(&crc::CRC_32_BASE91_D)),
    ("CRC-32/BZIP2", Crc::<u32>::new(&crc::CRC_32_BZIP2)),
    (
        "CRC-32/CD-ROM-EDC",
        Crc::<u32>::new(&crc::CRC_32_CD_ROM_EDC),
    ),
    ("CRC-32/CKSUM", Crc::<u32>::new(&crc::CRC_32_CKSUM)),
    ("CRC-32/ISCSI", Crc::<u32>::new(&crc::CRC_32_ISCSI)),
    ("CRC-32/ISO-HDLC", Crc::<u32>::new(&crc::CRC_32_ISO_HDLC)),
    ("CRC-32/JAMCRC", Crc::<u32>::new(&crc::CRC_32_JAMCRC)),
    ("CRC-32/MEF", Crc::<u32>::new(&crc::CRC_32_MEF)),
    ("CRC-32/MPEG-2", Crc::<u32>::new(&crc::CRC_32_MPEG_2)),
    ("CRC-32/XFER", Crc::<u32>::new(&crc::CRC_32_XFER)),
];

impl CrcAlgorithm {
    /// The algorithm of that catalogue name or alias (case-insensitive).
    pub fn by_name(name: &str) -> Option<CrcAlgorithm> {
        let name = ALIASES
            .iter()
            .find(|(alias, _)| alias.eq_ignore_ascii_case(name))
            .map_or(name, |(_, real)| real);
        let find = |n: &&str| n.eq_ignore_ascii_case(name);
        W8.iter()
            .find(|(n, _)| find(n))
            .map(|(_, a)| CrcAlgorithm::W8(a))
            .or_else(|| {
                W16.iter()
                    .find(|(n, _)| find(n))
                    .map(|(_, a)| CrcAlgorithm::W16(a))
            })
            .or_else(|| {
                W32.iter()
                    .find(|(n, _)| find(n))
                    .map(|(_, a)| CrcAlgorithm::W32(a))
            })
    }

    /// Every catalogue name, for error messages.
    pub fn names() -> impl Iterator<Item = &'static str> {
        W8.iter()
            .map(|(n, _)| *n)
            .chain(W16.iter().map(|(n, _)| *n))
            .chain(W32.iter().map(|(n, _)| *n))
    }

    /// The width in bits.
    pub fn width(self) -> u32 {
        match self {
            CrcAlgorithm::W8(_) => 8,
            CrcAlgorithm::W16(_) => 16,
            CrcAlgorithm::W32(_) => 32,
        }
    }

    /// The checksum of the concatenation of `parts`.
    pub fn checksum(self, parts: &[&[u8]]) -> u64 {
        match self {
            CrcAlgorithm::W8(c) => {
                let mut d = c.digest();
                parts.iter().for_each(|p| d.update(p));
                u64::from(d.finalize())
            }
            CrcAlgorithm::W16(c) => {
                let mut d = c.digest();
                parts.iter().for_each(|p| d.update(p));
                u64::from(d.finalize())
            }
            CrcAlgorithm::W32(c) => {
                let mut d = c.digest();
                parts.iter().for_each(|p| d.update(p));
                u64::from(d.finalize())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_entry_has_its_catalogue_check_value() {
        for name in CrcAlgorithm::names() {
            let a = CrcAlgorithm::by_name(name).unwrap();
            let check = match a {
                CrcAlgorithm::W8(c) => u64::from(c.algorithm.check),
                CrcAlgorithm::W16(c) => u64::from(c.algorithm.check),
                CrcAlgorithm::W32(c) => u64::from(c.algorithm.check),
            };
            assert_eq!(a.checksum(&[b"1234", b"56789"]), check, "{name}");
        }
        assert_eq!(CrcAlgorithm::by_name("crc-8/sae-j1850").unwrap().width(), 8);
        assert!(CrcAlgorithm::by_name("CRC-16/CCITT-FALSE").is_some());
        assert!(CrcAlgorithm::by_name("CRC-7/MMC").is_none());
    }
}
