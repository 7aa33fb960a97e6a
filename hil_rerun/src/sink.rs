//! Where a recording goes: `spawn`, `connect[=URL]`, `save[=FILE.rrd]` (the `--rerun` values).

use std::path::{Path, PathBuf};
use std::str::FromStr;

/// One destination of a recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SinkSpec {
    /// Start a viewer (`rerun` on `PATH`) and stream to it.
    Spawn,
    /// Stream to a running viewer's gRPC proxy; `None` is rerun's default
    /// (`rerun+http://127.0.0.1:9876/proxy`).
    Connect(Option<String>),
    /// Write an `.rrd` file; `None` is `recording.rrd` in the run directory.
    Save(Option<PathBuf>),
}

/// A `--rerun` value that is not one of the three forms.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "invalid --rerun value {value:?}: {why} (expected spawn, connect[=URL] or save[=FILE.rrd])"
)]
pub struct SinkSpecError {
    /// The value as given.
    pub value: String,
    /// What is wrong with it.
    pub why: &'static str,
}

impl FromStr for SinkSpec {
    type Err = SinkSpecError;

    fn from_str(value: &str) -> Result<Self, Self::Err> {
        let err = |why| SinkSpecError {
            value: value.to_owned(),
            why,
        };
        let (kind, arg) = match value.split_once('=') {
            Some((k, a)) => (k, Some(a)),
            None => (value, None),
        };
        match (kind, arg) {
            ("" | "save", None) => Ok(SinkSpec::Save(None)),
            ("save", Some("")) => Err(err("empty file name")),
            ("save", Some(file)) if !file.ends_with(".rrd") => {
                Err(err("the file name must end in .rrd"))
            }
            ("save", Some(file)) => Ok(SinkSpec::Save(Some(PathBuf::from(file)))),
            ("spawn", None) => Ok(SinkSpec::Spawn),
            ("spawn", Some(_)) => Err(err("spawn takes no value")),
            ("connect", None) => Ok(SinkSpec::Connect(None)),
            ("connect", Some("")) => Err(err("empty URL")),
            ("connect", Some(url)) if !url.starts_with("rerun") => Err(err(
                "the URL must be a rerun URL such as rerun+http://127.0.0.1:9876/proxy",
            )),
            ("connect", Some(url)) => Ok(SinkSpec::Connect(Some(url.to_owned()))),
            _ => Err(err("unknown kind")),
        }
    }
}

impl SinkSpec {
    /// The file a `save` writes, for a run in `run_dir`.
    pub fn save_path(&self, run_dir: &Path) -> Option<PathBuf> {
        match self {
            SinkSpec::Save(Some(p)) => Some(p.clone()),
            SinkSpec::Save(None) => Some(run_dir.join(crate::live::DEFAULT_FILE)),
            _ => None,
        }
    }

    /// Short name for reports: `spawn`, `connect URL`, `save FILE`.
    pub fn describe(&self, run_dir: &Path) -> String {
        match self {
            SinkSpec::Spawn => "spawn".into(),
            SinkSpec::Connect(url) => format!(
                "connect {}",
                url.as_deref().unwrap_or(rerun::DEFAULT_CONNECT_URL)
            ),
            SinkSpec::Save(_) => format!(
                "save {}",
                self.save_path(run_dir).unwrap_or_default().display()
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_three_forms_and_their_defaults() {
        assert_eq!("spawn".parse(), Ok(SinkSpec::Spawn));
        assert_eq!("connect".parse(), Ok(SinkSpec::Connect(None)));
        assert_eq!(
            "connect=rerun+http://10.0.0.2:9876/proxy".parse(),
            Ok(SinkSpec::Connect(Some(
                "rerun+http://10.0.0.2:9876/proxy".into()
            )))
        );
        assert_eq!("save".parse(), Ok(SinkSpec::Save(None)));
        assert_eq!("".parse(), Ok(SinkSpec::Save(None)));
        assert_eq!(
            "save=out/a.rrd".parse(),
            Ok(SinkSpec::Save(Some("out/a.rrd".into())))
        );
        assert_eq!(
            SinkSpec::Save(None).save_path(Path::new("runs/x")),
            Some(PathBuf::from("runs/x/recording.rrd"))
        );
    }

    #[test]
    fn bad_values_say_what_is_wrong() {
        for (value, why) in [
            ("sav", "unknown kind"),
            ("save=", "empty file name"),
            ("save=a.txt", "must end in .rrd"),
            ("spawn=1", "no value"),
            ("connect=http://x", "rerun URL"),
        ] {
            let e = value.parse::<SinkSpec>().unwrap_err().to_string();
            assert!(e.contains(why) && e.contains(value), "{value}: {e}");
        }
    }
}
