//! Bus load of the bench protocol, measured by the virtual bus's wire model.

use std::time::Duration;

use bench_can::CanBus;
use bench_can::virtual_bus::{Host, HostConfig, fresh_name};
use bench_can::wire_model::WireConfig;
use can_matrix::protocol::{BusProfile, Protocol};

/// One second of a profile's traffic through a virtual-time bus; returns the load the
/// broker's wire model reports.
fn measured_load(profile: BusProfile) -> f64 {
    let protocol = Protocol::bench();
    let (bitrate, data_bitrate) = protocol.bitrates();
    let cfg = HostConfig {
        wire: WireConfig {
            bitrate,
            data_bitrate,
        },
        virtual_time: true,
        ..HostConfig::default()
    };
    let mut host = Host::bind(&fresh_name("load"), cfg).unwrap();
    let frames = protocol.profile_frames(profile).unwrap();
    let tick = Duration::from_millis(2);
    let ticks = 500u32;
    for k in 0..ticks {
        host.set_virtual_time(u64::from(k) * tick.as_nanos() as u64);
        for (frame, period) in &frames {
            let every = (period.as_nanos() / tick.as_nanos()) as u32;
            if k % every == 0 {
                host.send(frame).unwrap();
            }
        }
    }
    host.set_virtual_time(u64::from(ticks) * tick.as_nanos() as u64);
    host.stats().load_percent()
}

#[test]
fn bench_profiles_stay_under_70_percent_at_1_mbit_500_hz() {
    let bucket = measured_load(BusProfile::BucketOnly);
    let three = measured_load(BusProfile::ThreeCylinders);
    println!(
        "bus load at 1 Mbit/s, 500 Hz: bucket only {bucket:.1} %, three cylinders {three:.1} %"
    );
    assert!(
        bucket < 70.0,
        "bucket-only profile loads the bus to {bucket:.1} %"
    );
    assert!(
        three < 70.0,
        "three-cylinder profile loads the bus to {three:.1} %"
    );
    // Sanity against the hand figures of the DBC comment (no stuffing .. worst case).
    assert!((37.6..=45.7).contains(&bucket), "bucket {bucket}");
    assert!((55.5..=67.4).contains(&three), "three {three}");
}
