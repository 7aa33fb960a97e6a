//! End-to-end profiles against the specification's layouts and an independent
//! implementation: AUTOSAR profiles 1 and 2 checked both ways with the `autosar-e2e`
//! Python package (a C implementation by ZF's Artur Drogunow; in the tests' venv), the
//! generic CRC profile against the catalogue, the `hil` profile against the bench
//! protocol's own frames.

use std::io::Write;
use std::process::{Command, Stdio};

use can_matrix::dbc::Dbc;
use can_matrix::e2e::{DataId, DerivedDataId, P1Mode, ProfileSpec, Protection};
use can_matrix::protocol::{BenchMessage, Encoder, Protocol, SyncMsg};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::protocol::python;

/// A message laid out as AUTOSAR profiles 1 and 2 expect it on CAN: CRC in byte 0,
/// counter in the low nibble of byte 1, the data id nibble in its high nibble.
const E2E_DBC: &str = "VERSION \"\"\n\nBU_: Ecu\n\n\
BO_ 291 Guarded: 8 Ecu\n \
SG_ Crc : 0|8@1+ (1,0) [0|255] \"\" Ecu\n \
SG_ Ctr : 8|4@1+ (1,0) [0|15] \"\" Ecu\n \
SG_ IdNibble : 12|4@1+ (1,0) [0|15] \"\" Ecu\n \
SG_ Value : 16|48@1+ (1,0) [0|281474976710655] \"\" Ecu\n\n\
BO_ 2566869248 Wide: 8 Ecu\n \
SG_ Value : 0|32@1+ (1,0) [0|4294967295] \"\" Ecu\n \
SG_ Seq : 32|8@1+ (1,0) [0|255] \"\" Ecu\n \
SG_ Check : 55|16@0+ (1,0) [0|65535] \"\" Ecu\n";

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn random_payload(rng: &mut ChaCha8Rng) -> Vec<u8> {
    (0..8).map(|_| rng.random::<u8>()).collect()
}

#[test]
fn autosar_profiles_1_and_2_agree_with_an_independent_implementation() {
    let dbc = Dbc::parse(E2E_DBC, "e2e.dbc").unwrap();
    let msg = dbc.message("Guarded").unwrap();
    let data_id_list: Vec<u8> = (0..16).map(|i| (i * 17 + 3) as u8).collect();
    let p2 = Protection::resolve(
        &ProfileSpec::AutosarP2 {
            crc: "Crc".into(),
            counter: "Ctr".into(),
            data_id_list: data_id_list.clone(),
        },
        msg,
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for (mode, name) in [
        (P1Mode::Both, "both"),
        (P1Mode::Alt, "alt"),
        (P1Mode::Low, "low"),
        (P1Mode::Nibble, "nibble"),
    ] {
        let data_id = 0x1A2Bu16;
        let p1 = Protection::resolve(
            &ProfileSpec::AutosarP1 {
                crc: "Crc".into(),
                counter: "Ctr".into(),
                data_id,
                data_id_mode: mode,
                data_id_nibble: (mode == P1Mode::Nibble).then(|| "IdNibble".into()),
            },
            msg,
        )
        .unwrap();
        assert_eq!(p1.counter_modulus(), Some(15));
        // Ours, protected here with every counter value; theirs, random payloads with a
        // counter, for the package to protect.
        let ours1: Vec<Vec<u8>> = (0..30)
            .map(|k| {
                let mut p = random_payload(&mut rng);
                p1.protect(&mut p, k);
                p
            })
            .collect();
        let ours2: Vec<Vec<u8>> = (0..32)
            .map(|k| {
                let mut p = random_payload(&mut rng);
                p2.protect(&mut p, k);
                p
            })
            .collect();
        let theirs1: Vec<(Vec<u8>, u64)> = (0..30)
            .map(|k| (random_payload(&mut rng), k % 15))
            .collect();
        let theirs2: Vec<(Vec<u8>, u64)> = (0..32)
            .map(|k| (random_payload(&mut rng), k % 16))
            .collect();
        let req = serde_json::json!({
            "p01": {
                "data_id": data_id, "mode": name,
                "ours": ours1.iter().map(|p| hex(p)).collect::<Vec<_>>(),
                "theirs": theirs1.iter().map(|(p, k)| (hex(p), k)).collect::<Vec<_>>(),
            },
            "p02": {
                "data_id_list": data_id_list,
                "ours": ours2.iter().map(|p| hex(p)).collect::<Vec<_>>(),
                "theirs": theirs2.iter().map(|(p, k)| (hex(p), k)).collect::<Vec<_>>(),
            },
        });
        let out = run_e2e_check(&req);
        let ok = |k: &str| -> Vec<bool> {
            out[k]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_bool().unwrap())
                .collect()
        };
        assert!(ok("p01_ours_ok").iter().all(|b| *b), "P1 {name}: {out}");
        assert!(ok("p02_ours_ok").iter().all(|b| *b), "P2: {out}");
        for (k, h) in ["p01_theirs", "p02_theirs"].iter().zip([&p1, &p2]) {
            for (i, t) in out[k].as_array().unwrap().iter().enumerate() {
                let payload = unhex(t.as_str().unwrap());
                let c = h.check(&payload);
                assert_eq!(c.crc_ok, Some(true), "{k} {name} #{i}: {t}");
                // A flipped bit anywhere the CRC covers fails the check.
                let mut bad = payload.clone();
                bad[7] ^= 0x10;
                assert_eq!(h.check(&bad).crc_ok, Some(false), "{k} {name} #{i}");
            }
        }
    }
}

fn run_e2e_check(req: &serde_json::Value) -> serde_json::Value {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/e2e_check.py");
    let py = python();
    let mut child = Command::new(&py)
        .arg(&script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", py.display()));
    child
        .stdin
        .take()
        .unwrap()
        .write_all(req.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{} failed (autosar-e2e installed? run scripts/test): {}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn the_hil_profile_is_the_bench_protocols_own_scheme() {
    let protocol = Protocol::bench();
    let dbc = protocol.dbc();
    let mut enc = Encoder::new(protocol);
    let sync = dbc.message("Sync").unwrap();
    let hil = Protection::resolve(&ProfileSpec::Hil, sync).unwrap();
    for tick in 0..20u32 {
        let f = enc
            .encode(&BenchMessage::Sync(SyncMsg {
                tick,
                period: 0.002,
            }))
            .unwrap();
        let data = bench_can::frame::payload(&f.frame).to_vec();
        let c = hil.check(&data);
        assert_eq!(c.crc_ok, Some(true), "tick {tick}");
        assert_eq!(c.counter, Some(u64::from(tick % 16)));
        // Protecting the same payload again gives the same bytes.
        let mut again = data.clone();
        hil.protect(&mut again, u64::from(tick));
        assert_eq!(again, data);
    }
}

#[test]
fn a_catalogued_crc_anywhere_in_the_payload_with_a_data_id() {
    let dbc = Dbc::parse(E2E_DBC, "e2e.dbc").unwrap();
    let msg = dbc.message("Wide").unwrap();
    let crc_spec = |algorithm: &str, data_id| ProfileSpec::Crc {
        crc: "Check".into(),
        algorithm: algorithm.into(),
        counter: Some("Seq".into()),
        modulus: None,
        data_id: Some(data_id),
        data_id_bytes: None,
    };
    let spec = crc_spec("CRC-16/IBM-3740", DataId::Value(0xBEEF));
    let p = Protection::resolve(&spec, msg).unwrap();
    assert_eq!(p.counter_modulus(), Some(256));
    let mut payload = vec![0x11, 0x22, 0x33, 0x44, 0, 0, 0, 0];
    p.protect(&mut payload, 300);
    assert_eq!(payload[4], 44, "300 mod 256");
    // CRC-16/IBM-3740 over EF BE (the data id, little endian) and bytes 0..=4 (bytes 6
    // and 7 hold the Motorola CRC signal), computed here by the crc crate directly.
    let crc = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740)
        .checksum(&[0xEF, 0xBE, 0x11, 0x22, 0x33, 0x44, 44, 0]);
    assert_eq!(
        u16::from_be_bytes([payload[6], payload[7]]),
        crc,
        "{payload:02X?}"
    );
    assert_eq!(p.check(&payload).crc_ok, Some(true));
    // The same payload under another data id fails.
    let other = Protection::resolve(
        &crc_spec("CRC-16/IBM-3740", DataId::Derived(DerivedDataId::CanId)),
        msg,
    )
    .unwrap();
    assert_eq!(other.check(&payload).crc_ok, Some(false));
    // Layouts a profile cannot have are refused with what is wrong.
    let err = Protection::resolve(
        &ProfileSpec::AutosarP1 {
            crc: "Check".into(),
            counter: "Seq".into(),
            data_id: 1,
            data_id_mode: P1Mode::Both,
            data_id_nibble: None,
        },
        msg,
    )
    .unwrap_err();
    assert_eq!(
        err.to_string(),
        "message Wide: end-to-end profile autosar_p1: signal Check must be 8 bits filling one byte"
    );
    let err = Protection::resolve(&crc_spec("CRC-9/NOPE", DataId::Value(1)), msg).unwrap_err();
    assert!(
        err.to_string()
            .contains("unknown CRC algorithm CRC-9/NOPE; known: CRC-8/AUTOSAR"),
        "{err}"
    );
}
