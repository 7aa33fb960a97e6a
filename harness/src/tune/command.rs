//! How a tuner (or `hil paper`) hands gains to a controller process: by rewriting the
//! scenario's controller command line.
//!
//! A controller takes its gains from a file, from its command line, or both. The rules,
//! applied to each argv element in order:
//!
//! * `{gains}` is replaced by the path of the gains file written for this run;
//! * `{algo}` is replaced by the algorithm name (when the tuner knows one);
//! * `{NAME}` for each tuned parameter `NAME` is replaced by its value (shortest decimal
//!   that reads back to the same `f64`), for controllers that take gains as flags:
//!   `my-ctrl --bus {bus} --kp {kp} --ki {ki}`;
//! * without a `{gains}` placeholder, the argument after `--gains` (or the value of
//!   `--gains=FILE`) is replaced; without `{algo}`, likewise the one after `--algo`. So a
//!   scenario written for `hil run` (`bench-controller ... --algo pid --gains
//!   ../gains/pid_bench.toml`) can be tuned and compared as it is.
//!
//! `{bus}` is left for the runner. A command that carries the gains neither as a file nor
//! as a placeholder for every tuned parameter is refused: every evaluation would run the
//! same controller and the tuning would be meaningless.

use std::path::Path;

/// What to put into a controller command.
#[derive(Debug, Clone, Default)]
pub struct Substitution<'a> {
    /// Algorithm name for `{algo}` / `--algo`.
    pub algorithm: Option<&'a str>,
    /// The gains file for `{gains}` / `--gains`.
    pub gains: Option<&'a Path>,
    /// Parameter values for `{NAME}` placeholders.
    pub values: &'a [(String, f64)],
}

/// The command does not carry the gains.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "controller command `{command}` does not take the gains: put `{{gains}}` where the gains \
     file goes (or a `--gains FILE` argument), or `{{NAME}}` for each tuned parameter ({missing})"
)]
pub struct CommandError {
    /// The command, joined with spaces.
    pub command: String,
    /// The parameters without a placeholder.
    pub missing: String,
}

fn replace_flag_value(argv: &mut [String], flag: &str, value: &str) -> bool {
    let eq = format!("{flag}=");
    for i in 0..argv.len() {
        if argv[i] == flag && i + 1 < argv.len() {
            argv[i + 1] = value.to_string();
            return true;
        }
        if argv[i].starts_with(&eq) {
            argv[i] = format!("{eq}{value}");
            return true;
        }
    }
    false
}

/// Rewrites `argv` (see the [module docs](self)).
pub fn substitute(argv: &[String], s: &Substitution<'_>) -> Result<Vec<String>, CommandError> {
    let has = |p: &str| argv.iter().any(|a| a.contains(p));
    let has_gains_placeholder = has("{gains}");
    let has_algo_placeholder = has("{algo}");
    let mut missing = Vec::new();
    for (name, _) in s.values {
        if !has(&format!("{{{name}}}")) {
            missing.push(name.as_str());
        }
    }
    let mut out: Vec<String> = argv
        .iter()
        .map(|a| {
            let mut a = a.clone();
            if let Some(g) = s.gains {
                a = a.replace("{gains}", &g.display().to_string());
            }
            if let Some(algo) = s.algorithm {
                a = a.replace("{algo}", algo);
            }
            for (name, v) in s.values {
                a = a.replace(&format!("{{{name}}}"), &format!("{v}"));
            }
            a
        })
        .collect();
    let mut gains_passed = s.gains.is_some() && has_gains_placeholder;
    if let Some(g) = s.gains.filter(|_| !has_gains_placeholder) {
        gains_passed = replace_flag_value(&mut out, "--gains", &g.display().to_string());
    }
    if let Some(algo) = s.algorithm.filter(|_| !has_algo_placeholder) {
        replace_flag_value(&mut out, "--algo", algo);
    }
    if !gains_passed && !missing.is_empty() {
        return Err(CommandError {
            command: argv.join(" "),
            missing: missing.join(", "),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn argv(s: &str) -> Vec<String> {
        s.split(' ').map(str::to_string).collect()
    }

    #[test]
    fn replaces_flags_of_a_run_scenario() {
        let g = Path::new("/t/gains.toml");
        let out = substitute(
            &argv("bench-controller --bus {bus} --algo pid --gains ../g.toml"),
            &Substitution {
                algorithm: Some("smbc"),
                gains: Some(g),
                values: &[("k1".into(), 2.5)],
            },
        )
        .unwrap();
        assert_eq!(
            out.join(" "),
            "bench-controller --bus {bus} --algo smbc --gains /t/gains.toml"
        );
        let out = substitute(
            &argv("c --gains=x --algo=pid"),
            &Substitution {
                algorithm: Some("smbc"),
                gains: Some(g),
                values: &[],
            },
        )
        .unwrap();
        assert_eq!(out.join(" "), "c --gains=/t/gains.toml --algo=smbc");
    }

    #[test]
    fn placeholders() {
        let values = [("kp".to_string(), 300.0), ("ki".to_string(), 0.1)];
        let out = substitute(
            &argv("ctrl --bus {bus} --kp {kp} --ki={ki}"),
            &Substitution {
                algorithm: None,
                gains: Some(Path::new("/g")),
                values: &values,
            },
        )
        .unwrap();
        assert_eq!(out.join(" "), "ctrl --bus {bus} --kp 300 --ki=0.1");
        let e = substitute(
            &argv("ctrl --bus {bus} --kp {kp}"),
            &Substitution {
                algorithm: None,
                gains: Some(Path::new("/g")),
                values: &values,
            },
        )
        .unwrap_err();
        assert_eq!(e.missing, "ki");
        assert!(e.to_string().contains("{gains}"), "{e}");
    }
}
