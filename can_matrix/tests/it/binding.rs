//! Bindings resolved against their DBCs: the shipped bench binding, and what a binding
//! that does not fit its DBC is told.

use std::path::{Path, PathBuf};
use std::time::Duration;

use can_matrix::binding::{Binding, BindingFile, OnTimeout, RxRole, SendType};
use can_matrix::dbc::Dbc;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A binding's text resolved against a DBC's text.
fn resolve(binding: &str, dbc: &str) -> Result<Binding, Vec<String>> {
    let file: BindingFile = toml::from_str(binding).map_err(|e| vec![e.to_string()])?;
    let dbc = Dbc::parse(dbc, "test.dbc").unwrap();
    Binding::resolve(&file, dbc).map_err(|es| es.iter().map(|e| e.to_string()).collect())
}

#[test]
fn the_shipped_bench_binding_resolves_with_the_dbcs_timing_and_profiles() {
    let root = workspace();
    let text = std::fs::read_to_string(root.join("fixtures/bindings/bench.toml")).unwrap();
    let file: BindingFile = toml::from_str(&text).unwrap();
    let dbc = Dbc::from_file(root.join("fixtures/bindings").join(&file.dbc)).unwrap();
    let b = Binding::resolve(&file, dbc).unwrap();
    let names: Vec<&str> = b.tx.iter().map(|m| b.tx_def(m).name()).collect();
    assert_eq!(names[..2], ["Sync", "Plant_Status"]);
    assert_eq!(b.tx.len(), 11);
    let pacing = b.pacing.unwrap();
    assert_eq!(b.tx_def(&b.tx[pacing.tick]).name(), "Sync");
    assert_eq!(b.rx_def(&b.rx[pacing.answer]).name(), "Valve_Cmd");
    // Every sent message is cyclic at the DBC's 2 ms, protected by the hil profile.
    for m in &b.tx {
        assert_eq!(m.timing.send, SendType::Cyclic, "{}", b.tx_def(m).name());
        assert_eq!(m.timing.cycle, Some(Duration::from_millis(2)));
        assert_eq!(m.protection.profile(), "hil");
        assert_eq!(m.protection.counter_modulus(), Some(16));
    }
    // Profiles from the HilProfiles attribute.
    let arm =
        b.tx.iter()
            .find(|m| b.tx_def(m).name() == "Arm_Motion")
            .unwrap();
    assert_eq!(
        arm.profiles.as_deref(),
        Some(&["ThreeCylinders".to_string()][..])
    );
    assert_eq!(
        b.profile_for(&["bucket".into()]).unwrap().name,
        "BucketOnly"
    );
    assert_eq!(
        b.profile_for(&["arm".into(), "bucket".into()])
            .unwrap()
            .name,
        "ThreeCylinders"
    );
    // The two halves of the bucket reference share a counter.
    let groups: Vec<Option<usize>> =
        b.tx.iter()
            .filter(|m| b.tx_def(m).name().starts_with("Bucket_Ref"))
            .map(|m| m.counter_group)
            .collect();
    assert_eq!(groups, [Some(0), Some(0)]);
    // The status mode through the DBC's value table.
    let status =
        b.tx.iter()
            .find(|m| b.tx_def(m).name() == "Plant_Status")
            .unwrap();
    let mode = status
        .signals
        .iter()
        .find(|s| s.port == "status.mode")
        .unwrap();
    assert_eq!(mode.state_raw("running"), Some(2));
    assert_eq!(mode.state_raw("estop"), Some(4));
    assert_eq!(mode.state_raw("safe_state"), Some(3));
    // Received: the heartbeat and the E-stop by role, timeouts from the cycle times.
    let hb =
        b.rx.iter()
            .find(|m| m.role == Some(RxRole::Heartbeat))
            .unwrap();
    assert_eq!(hb.timeout, Some(Duration::from_millis(60)));
    let estop = b.rx.iter().find(|m| m.role == Some(RxRole::Estop)).unwrap();
    assert_eq!(estop.timeout, None);
    let source = estop
        .signals
        .iter()
        .find(|s| s.port == "estop.source")
        .unwrap();
    assert_eq!(source.state_name(2), Some("operator"));
    let valve = &b.rx[pacing.answer];
    assert_eq!(valve.on_timeout, OnTimeout::SafeState);
    let en = valve
        .signals
        .iter()
        .find(|s| s.port == "bucket.valve_command")
        .unwrap();
    assert_eq!(
        en.enabled_by,
        Some(b.rx_def(valve).signal_index("Valve_Bucket_En").unwrap())
    );
}

const DBC: &str = "VERSION \"\"\n\nBU_: Plant Ctrl\n\n\
BO_ 2566848545 Sensor: 8 Plant\n \
SG_ Pos : 0|16@1+ (0.1,0) [0|6553.5] \"mm\" Ctrl\n \
SG_ Mode : 16|4@1+ (1,0) [0|15] \"\" Ctrl\n\n\
BO_ 290 Command: 8 Ctrl\n \
SG_ Valve : 0|16@1- (0.01,0) [-100|100] \"%\" Plant\n\n\
BA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 65535;\n\
BA_DEF_ BO_ \"GenMsgSendType\" ENUM \"Cyclic\",\"Event\",\"IfActive\",\"Weird\";\n\
BA_DEF_DEF_ \"GenMsgCycleTime\" 0;\n\
BA_DEF_DEF_ \"GenMsgSendType\" \"Cyclic\";\n\
BA_ \"GenMsgCycleTime\" BO_ 2566848545 10;\n\
BA_ \"GenMsgCycleTime\" BO_ 290 20;\n";

#[test]
fn a_29_bit_message_by_id_with_its_dbc_timing() {
    let b = resolve(
        "dbc = \"x.dbc\"\n[[tx]]\nmessage = 0x18FF0021\n[tx.signals]\nPos = \"boom.position\"\n\
         [[rx]]\nmessage = \"Command\"\non_timeout = \"hold\"\n[rx.signals]\nValve = { port = \"boom.valve_command\", scale = 10.0 }\n",
        DBC,
    )
    .unwrap();
    assert_eq!(b.tx_def(&b.tx[0]).name(), "Sensor");
    assert_eq!(b.tx[0].timing.cycle, Some(Duration::from_millis(10)));
    assert_eq!(b.rx[0].timeout, Some(Duration::from_millis(60)));
    assert_eq!(b.rx[0].on_timeout, OnTimeout::Hold);
    assert_eq!(b.rx[0].signals[0].scale, Some(10.0));
    assert!(b.pacing.is_none());
}

#[test]
fn what_does_not_fit_the_dbc_is_named_by_field() {
    let errors = resolve(
        "dbc = \"x.dbc\"\n\
         [[tx]]\nmessage = \"Sensr\"\n\
         [[tx]]\nmessage = \"Sensor\"\n[tx.signals]\nPoss = \"boom.position\"\nMode = \"status.mode\"\n\
         [[rx]]\nmessage = \"Command\"\n[rx.signals]\nValve = \"boom.valve_command\"\n\
         [[rx]]\nmessage = 290\n",
        DBC,
    )
    .unwrap_err();
    let all = errors.join("\n");
    for want in [
        "tx[0].message: test.dbc has no message Sensr; its messages: Sensor, Command",
        "tx[1].signals.Poss: message Sensor has no signal Poss; its signals: Pos, Mode",
        "tx[1].signals.Mode.values: port status.mode takes named states, and signal Mode has no value table",
        "rx[1].message: message Command (id 122) is bound twice: rx[0] binds it too",
    ] {
        assert!(all.contains(want), "missing `{want}` in:\n{all}");
    }
    let errors = resolve(
        "dbc = \"x.dbc\"\n[[rx]]\nmessage = \"Command\"\n[rx.signals]\nValve = \"boom.valve_command\"\n\
         [[rx]]\nmessage = \"Sensor\"\n[rx.signals]\nPos = \"boom.valve_command\"\n\
         [pacing]\ntick = \"Sensor\"\nanswer = \"Command\"\n",
        DBC,
    )
    .unwrap_err()
    .join("\n");
    assert!(errors.contains("rx[1].signals.Pos: port boom.valve_command is bound twice: rx[0].signals.Valve drives it too"), "{errors}");
    assert!(
        errors.contains("pacing.tick: Sensor is not a [[tx]] message of this binding"),
        "{errors}"
    );
    // A typo in a field name is refused by the file's schema.
    let errors = resolve("dbc = \"x.dbc\"\n[[tx]]\nmesage = \"Sensor\"\n", DBC).unwrap_err();
    assert!(errors[0].contains("unknown field `mesage`"), "{errors:?}");
}

#[test]
fn a_binding_file_that_does_not_fit_is_told_so_with_its_lines() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("m.dbc"), DBC).unwrap();
    let path = dir.path().join("b.toml");
    std::fs::write(
        &path,
        "dbc = \"m.dbc\"\n\n[[tx]]\nmessage = \"Sensor\"\n[tx.signals]\nPos = \"boom.position\"\nMood = \"status.mode\"\n",
    )
    .unwrap();
    let e = can_matrix::binding::load(&path).unwrap_err().to_string();
    assert_eq!(
        e,
        format!(
            "{}:7: tx[0].signals.Mood: message Sensor has no signal Mood; its signals: Pos, Mode",
            path.display()
        )
    );
    // A DBC that does not exist, or does not parse: its own file and line.
    std::fs::write(&path, "dbc = \"missing.dbc\"\n").unwrap();
    let e = can_matrix::binding::load(&path).unwrap_err().to_string();
    assert!(e.contains("missing.dbc") && e.contains("dbc:"), "{e}");
    std::fs::write(
        dir.path().join("bad.dbc"),
        "VERSION \"\"\n\nBO_ 12 X: 8 Node\n SG_ A : 0|8@1+ (1,0 [0|1] \"\" Node\n",
    )
    .unwrap();
    std::fs::write(&path, "dbc = \"bad.dbc\"\n").unwrap();
    let e = can_matrix::binding::load(&path).unwrap_err().to_string();
    assert!(e.contains("bad.dbc:4:"), "{e}");
    // TOML that is not a binding: the line of the bad key.
    std::fs::write(
        &path,
        "dbc = \"m.dbc\"\n[[rx]]\nmessage = \"Command\"\ntimeot_ms = 3\n",
    )
    .unwrap();
    let e = can_matrix::binding::load(&path).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!("{}:", path.display())) && e.contains("unknown field `timeot_ms`"),
        "{e}"
    );
}
