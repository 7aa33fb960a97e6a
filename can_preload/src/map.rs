//! Which interface names are virtual buses: `HIL_CAN_MAP`.
//!
//! `HIL_CAN_MAP=vcan0=virtual:bench,can1=virtual:body` maps the SocketCAN interface
//! `vcan0` to the virtual bus `bench` and `can1` to `body`. Each mapped interface gets an
//! interface index of its own, [`IFINDEX_BASE`] + its position, far above the small
//! numbers the kernel gives real interfaces, so `if_nametoindex`, `SIOCGIFINDEX`, `bind`
//! and `SIOCGIFNAME` agree on it and never collide with a real one.

use std::fmt;

/// The environment variable that holds the map.
pub const ENV: &str = "HIL_CAN_MAP";

/// Interface index of the first mapped interface.
pub const IFINDEX_BASE: i32 = 0x4843_0000;

/// `IFNAMSIZ - 1`: the longest interface name the kernel takes.
pub const MAX_NAME: usize = 15;

/// One mapped interface.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Iface {
    /// The interface name programs use (`vcan0`).
    pub name: String,
    /// The virtual bus it is (`bench`).
    pub bus: String,
    /// Its interface index.
    pub ifindex: i32,
}

/// The interfaces of `HIL_CAN_MAP`, in its order.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Map {
    ifaces: Vec<Iface>,
}

/// Why `HIL_CAN_MAP` cannot be read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MapError {
    /// 1-based position of the entry.
    pub entry: usize,
    /// The entry's text.
    pub text: String,
    /// What is wrong.
    pub why: String,
}

impl fmt::Display for MapError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{ENV}: entry {} '{}': {} (expected NAME=virtual:BUS, e.g. vcan0=virtual:bench)",
            self.entry, self.text, self.why
        )
    }
}

impl Map {
    /// Parses the map's text: comma-separated `NAME=virtual:BUS` entries (blanks around
    /// entries ignored, an empty text maps nothing).
    pub fn parse(text: &str) -> Result<Map, MapError> {
        let mut ifaces: Vec<Iface> = Vec::new();
        for (i, raw) in text.split(',').enumerate() {
            let entry = raw.trim();
            if entry.is_empty() {
                continue;
            }
            let fail = |why: String| MapError {
                entry: i + 1,
                text: entry.to_string(),
                why,
            };
            let (name, target) = entry.split_once('=').ok_or_else(|| fail("no '='".into()))?;
            let (name, target) = (name.trim(), target.trim());
            check_name(name).map_err(|w| fail(w.to_string()))?;
            let bus = target.strip_prefix("virtual:").ok_or_else(|| {
                fail(format!(
                    "'{target}' is not a virtual bus: only virtual:BUS can be mapped (a \
                     real interface needs no mapping)"
                ))
            })?;
            check_bus(bus).map_err(|w| fail(w.to_string()))?;
            if ifaces.iter().any(|f| f.name == name) {
                return Err(fail(format!("interface {name} is mapped twice")));
            }
            ifaces.push(Iface {
                name: name.to_string(),
                bus: bus.to_string(),
                ifindex: IFINDEX_BASE + ifaces.len() as i32,
            });
        }
        Ok(Map { ifaces })
    }

    /// The mapped interfaces.
    pub fn ifaces(&self) -> &[Iface] {
        &self.ifaces
    }

    /// The interface of a name.
    pub fn by_name(&self, name: &str) -> Option<&Iface> {
        self.ifaces.iter().find(|f| f.name == name)
    }

    /// The interface of an index.
    pub fn by_index(&self, ifindex: i32) -> Option<&Iface> {
        self.ifaces.iter().find(|f| f.ifindex == ifindex)
    }

    /// The interface of a bus.
    pub fn by_bus(&self, bus: &str) -> Option<&Iface> {
        self.ifaces.iter().find(|f| f.bus == bus)
    }

    /// Nothing mapped.
    pub fn is_empty(&self) -> bool {
        self.ifaces.is_empty()
    }
}

fn check_name(name: &str) -> Result<(), &'static str> {
    if name.is_empty() {
        return Err("empty interface name");
    }
    if name.len() > MAX_NAME {
        return Err("interface name longer than 15 bytes (the kernel's IFNAMSIZ)");
    }
    if name == "." || name == ".." || name.bytes().any(|b| b == b'/' || b == b':' || b <= b' ') {
        return Err("interface name with '/', ':' or white space (the kernel refuses those)");
    }
    Ok(())
}

fn check_bus(bus: &str) -> Result<(), &'static str> {
    if bus.is_empty() {
        return Err("empty bus name");
    }
    if !bus
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b"-_.".contains(&b))
        || bus.starts_with('.')
    {
        return Err("bus name other than letters, digits, '-', '_' and '.' (not first)");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_get_their_own_indices_in_order() {
        let m = Map::parse(" vcan0=virtual:bench , can1=virtual:body,").unwrap();
        assert_eq!(m.ifaces().len(), 2);
        assert_eq!(m.by_name("vcan0").unwrap().bus, "bench");
        assert_eq!(m.by_name("can1").unwrap().ifindex, IFINDEX_BASE + 1);
        assert_eq!(m.by_index(IFINDEX_BASE).unwrap().name, "vcan0");
        assert_eq!(m.by_bus("body").unwrap().name, "can1");
        assert!(m.by_name("can2").is_none() && m.by_index(1).is_none());
        assert!(Map::parse("").unwrap().is_empty());
    }

    #[test]
    fn bad_entries_are_named() {
        for (text, entry, why) in [
            ("vcan0", 1, "no '='"),
            ("vcan0=virtual:a,vcan0=virtual:b", 2, "mapped twice"),
            ("vcan0=socketcan:can0", 1, "not a virtual bus"),
            ("a=virtual:", 1, "empty bus name"),
            ("=virtual:x", 1, "empty interface name"),
            ("abcdefghijklmnop=virtual:x", 1, "longer than 15"),
            ("a/b=virtual:x", 1, "'/'"),
            ("ok=virtual:x, bad=virtual:../x", 2, "bus name other than"),
        ] {
            let e = Map::parse(text).unwrap_err();
            assert_eq!(e.entry, entry, "{text}");
            let msg = e.to_string();
            assert!(msg.contains(why) && msg.contains(ENV), "{text}: {msg}");
        }
    }
}
