//! `[realtime]`: the real-time settings of a scenario.
//!
//! A bench's timing set-up (which CPUs, which priorities, how long to spin) is tuned for
//! the test it serves and the machine it runs on, so it belongs in the scenario next to
//! the period and the controller, not in every command line that runs it. The fields are
//! named after `hil run`'s flags (`--spin-us` is `spin_us`, ...), take the same values
//! (`"none"` included), and the flags override them one by one
//! ([`crate::realtime::Settings::over`]). Like the flags, they are ignored in lockstep.
//!
//! Checked in stage 1 with the rest of the file: types by serde (an integer or `"none"`
//! for priorities and CPUs), then ranges by [`RealtimeSection::validate`]; every error
//! names the file, the line and `realtime.<field>`.

use std::fmt;

use serde::Deserialize;
use serde::de::{self, Deserializer, Visitor};

use plant_models::config::Validator;

use crate::realtime::{PRIORITIES, Settings};

/// An integer or the string `"none"` (a request left out), as the flags take them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OrNone(pub Option<i64>);

impl<'de> Deserialize<'de> for OrNone {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = OrNone;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number or `none`")
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<OrNone, E> {
                Ok(OrNone(Some(v)))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<OrNone, E> {
                i64::try_from(v)
                    .map(|v| OrNone(Some(v)))
                    .map_err(|_| E::invalid_value(de::Unexpected::Unsigned(v), &self))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<OrNone, E> {
                if v == "none" {
                    Ok(OrNone(None))
                } else {
                    Err(E::invalid_value(de::Unexpected::Str(v), &self))
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// `[realtime]` as written; every field optional (absent: the flag's, else the default).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealtimeSection {
    /// `--spin-us`: spin this long before each deadline, µs.
    pub spin_us: Option<u64>,
    /// `--rt-priority`: `SCHED_FIFO` priority of the harness (1-99) or `"none"`.
    pub rt_priority: Option<OrNone>,
    /// `--cpu`: the CPU to pin the harness to, or `"none"`.
    pub cpu: Option<OrNone>,
    /// `--controller-cpu`: the CPU to pin the controller to, or `"none"`.
    pub controller_cpu: Option<OrNone>,
    /// `--controller-rt-priority`: `SCHED_FIFO` priority of the controller (1-99) or
    /// `"none"`.
    pub controller_rt_priority: Option<OrNone>,
    /// `mlock = false` is `--no-mlock`: do not lock memory.
    pub mlock: Option<bool>,
}

impl RealtimeSection {
    /// Checks the ranges (inside the validator's `realtime` section): priorities 1 to 99,
    /// CPUs >= 0.
    pub fn validate(&self, v: &mut Validator) {
        for (field, p) in [
            ("rt_priority", self.rt_priority),
            ("controller_rt_priority", self.controller_rt_priority),
        ] {
            if let Some(OrNone(Some(p))) = p
                && !i32::try_from(p).is_ok_and(|p| PRIORITIES.contains(&p))
            {
                v.fail(
                    field,
                    format!(
                        "SCHED_FIFO priorities are {} to {} (or `none`), got {p}",
                        PRIORITIES.start(),
                        PRIORITIES.end()
                    ),
                );
            }
        }
        for (field, c) in [("cpu", self.cpu), ("controller_cpu", self.controller_cpu)] {
            if let Some(OrNone(Some(c))) = c
                && c < 0
            {
                v.fail(
                    field,
                    format!("must be a CPU number >= 0 or `none`, got {c}"),
                );
            }
        }
    }

    /// The settings, for [`Settings::over`] and [`Settings::options`] (after
    /// [`validate`](Self::validate): the ranges hold).
    pub fn settings(&self) -> Settings {
        let prio = |p: Option<OrNone>| p.map(|OrNone(p)| p.map(|p| p as i32));
        let cpu = |c: Option<OrNone>| c.map(|OrNone(c)| c.map(|c| c as usize));
        Settings {
            spin_us: self.spin_us,
            rt_priority: prio(self.rt_priority),
            cpu: cpu(self.cpu),
            controller_cpu: cpu(self.controller_cpu),
            controller_rt_priority: prio(self.controller_rt_priority),
            mlock: self.mlock,
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::scenario::{Scenario, ScenarioError};

    /// A valid lockstep scenario with `realtime` as its `[realtime]` table, written to a
    /// file of its own, and loaded. `[realtime]` starts on line 11.
    fn load(realtime: &str) -> (Result<Scenario, ScenarioError>, tempfile::TempDir) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rt.toml");
        let text = format!(
            "name = \"rt\"\nduration = 1.0\nmode = \"realtime\"\n\n\
             [plant]\nname = \"bench_cylinder\"\n\n\
             [controller]\ncommand = [\"ctrl\"]\n\n\
             [realtime]\n{realtime}\n\n\
             [reference.bucket]\nkind = \"step\"\nfrom = 0.05\nto = 0.1\n"
        );
        std::fs::write(&path, text).unwrap();
        (Scenario::load(&path), dir)
    }

    fn error(realtime: &str) -> String {
        let (r, dir) = load(realtime);
        let e = r.expect_err(realtime).to_string();
        let file = dir.path().join("rt.toml").display().to_string();
        e.strip_prefix(&file)
            .unwrap_or_else(|| panic!("{e:?} does not name {file}"))
            .to_string()
    }

    #[test]
    fn every_field_is_read_and_none_leaves_a_request_out() {
        let (s, _dir) = load(
            "spin_us = 50\nrt_priority = 90\ncpu = \"none\"\ncontroller_cpu = 0\n\
             controller_rt_priority = \"none\"\nmlock = false",
        );
        let o = s.unwrap().file.realtime.settings().options();
        assert_eq!(o.spin, std::time::Duration::from_micros(50));
        assert_eq!(o.request.priority, Some(90));
        assert_eq!(o.request.cpu, None);
        assert_eq!(o.request.controller_cpu, Some(0));
        assert_eq!(o.request.controller_priority, None);
        assert!(!o.request.mlock);
    }

    #[test]
    fn no_table_means_the_defaults() {
        let (s, _dir) = load("");
        let s = s.unwrap();
        assert_eq!(
            s.file.realtime.settings().options(),
            crate::realtime::RealtimeOptions::default()
        );
    }

    #[test]
    fn bad_values_name_the_line_and_the_field() {
        for (table, want) in [
            (
                "spin_us = 50\nrt_priority = 0",
                ":13: realtime.rt_priority: SCHED_FIFO priorities are 1 to 99 (or `none`), got 0",
            ),
            (
                "controller_rt_priority = 100",
                ":12: realtime.controller_rt_priority: SCHED_FIFO priorities are 1 to 99 (or `none`), got 100",
            ),
            (
                "cpu = -1",
                ":12: realtime.cpu: must be a CPU number >= 0 or `none`, got -1",
            ),
            (
                "\ncontroller_cpu = \"one\"",
                ":13: realtime.controller_cpu: ",
            ),
            ("rt_priority = \"high\"", ":12: realtime.rt_priority: "),
            ("spin_us = -5", ":12: realtime.spin_us: "),
            ("mlock = \"yes\"", ":12: realtime.mlock: "),
            (
                "priority = 80",
                ":12: realtime.priority: unknown field `priority`",
            ),
        ] {
            let e = error(table);
            assert!(
                e.starts_with(want),
                "{table:?}: {e:?} does not start with {want:?}"
            );
        }
        // The type errors say what is expected.
        assert!(error("cpu = \"one\"").contains("a number or `none`"));
        assert!(error("rt_priority = 1.5").contains("a number or `none`"));
    }
}
