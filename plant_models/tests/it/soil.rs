//! The excavator's soil force (Reece's equation with McKyes' factors) and its collision
//! events.

use plant_models::Plant;
use plant_models::excavator::Excavator;

use crate::common::DT;
use crate::excavator::{excavator, urdf_joint_origins};

fn out(p: &Excavator, name: &str) -> f64 {
    p.output(name).unwrap_or_else(|| panic!("no output {name}"))
}

/// World position of the cutting edge (the plant's bodies).
fn edge(p: &Excavator) -> [f64; 3] {
    let (x, _) = p.world().point(&p.model().frames["bucket_tip"]);
    [x.x, x.y, x.z]
}

/// Height of the cutting edge by hand: the side-view chain of the URDF's joint origins at
/// the plant's reported joint angles (every joint turns about -y).
fn hand_edge_height(p: &Excavator) -> f64 {
    let o = urdf_joint_origins();
    let a1 = out(p, "boom_joint.angle");
    let a2 = a1 + out(p, "arm_joint.angle");
    let a3 = a2 + out(p, "bucket_joint.angle");
    o("swing_joint")[2]
        + o("boom_joint")[2]
        + o("arm_joint")[0] * a1.sin()
        + o("bucket_joint")[0] * a2.sin()
        + o("bucket_tip_joint")[0] * a3.sin()
}

/// Reece's equation by hand: McKyes' factors on a 0.001 deg grid of failure-plane angles,
/// the least force. Angles in degrees, the rest SI.
#[allow(clippy::too_many_arguments)]
fn hand_reece(
    d: f64,
    alpha_deg: f64,
    gamma: f64,
    c: f64,
    ca: f64,
    q: f64,
    phi_deg: f64,
    delta_deg: f64,
    w: f64,
) -> (f64, f64) {
    let (a, phi, delta) = (
        alpha_deg.to_radians(),
        phi_deg.to_radians(),
        delta_deg.to_radians(),
    );
    let cot = |x: f64| 1.0 / x.tan();
    let mut best = (f64::INFINITY, 0.0);
    for i in 1000..89_000 {
        let b = (i as f64 * 1e-3).to_radians();
        let den = (a + delta).cos() + (a + delta).sin() * cot(b + phi);
        if den <= 0.0 {
            continue;
        }
        let n_gamma = (cot(a) + cot(b)) / (2.0 * den);
        let n_c = (1.0 + cot(b) * cot(b + phi)) / den;
        let n_a = (1.0 - cot(a) * cot(b + phi)) / den;
        let n_q = (cot(a) + cot(b)) / den;
        let f = w * (gamma * 9.81 * d * d * n_gamma + c * d * n_c + ca * d * n_a + q * d * n_q);
        if f < best.0 {
            best = (f, b.to_degrees());
        }
    }
    best
}

fn inputs(p: &Excavator, u: [f64; 3]) -> Vec<f64> {
    let mut v = vec![0.0; p.ports().inputs().len()];
    for c in 0..3 {
        v[2 * c] = u[c];
    }
    v
}

#[test]
fn reece_force_at_a_known_depth_matches_the_hand_computation() {
    // the reset pose with the ground 0.10 m above the edge; the arm valve cracked open so
    // that the edge creeps through the soil (quasi-static: cm/s) at a nearly constant depth
    let z0 = edge(&excavator(&[]))[2];
    let ground = format!("ground.height = {}", z0 + 0.10);
    let mut p = excavator(&[
        "soil.enabled = true",
        "soil.regularisation_velocity = 1e-5",
        "soil.surcharge = 3000.0",
        &ground,
    ]);
    let u = inputs(&p, [0.0, 1.0, 0.0]);
    let mut checked = 0;
    let mut worst = 0.0_f64;
    for k in 0..150 {
        p.step(DT, &u).unwrap();
        let (d, alpha, f) = (
            out(&p, "soil.depth"),
            out(&p, "soil.rake_angle"),
            out(&p, "soil.force"),
        );
        let hand_depth = (z0 + 0.10) - hand_edge_height(&p);
        assert!(
            (d - hand_depth).abs() < 1e-3,
            "depth {d} vs hand {hand_depth}"
        );
        if k < 50 || f == 0.0 {
            continue;
        }
        let (hand, beta) = hand_reece(
            d,
            alpha.to_degrees(),
            1700.0,
            5e3,
            2e3,
            3e3,
            32.0,
            20.0,
            0.45,
        );
        let err = (f - hand) / hand;
        worst = worst.max(err.abs());
        if checked == 0 {
            println!(
                "edge {:.4} m deep (hand {hand_depth:.4}), rake {:.2} deg: plant {f:.1} N, hand \
                 Reece/McKyes {hand:.1} N at beta {beta:.2} deg ({:+.4} %)",
                d,
                alpha.to_degrees(),
                100.0 * err
            );
        }
        checked += 1;
    }
    println!("{checked} steps compared, worst {:.4} %", 100.0 * worst);
    assert!(checked > 50, "the edge must move through the soil");
    assert!(worst < 1e-3);
}

#[test]
fn digging_force_rises_with_depth_opposes_motion_and_takes_energy_out() {
    // the edge 2 cm above the ground; boom down and arm in drive it into the soil
    let z0 = edge(&excavator(&[]))[2];
    let ground = format!("ground.height = {}", z0 - 0.02);
    let mut p = excavator(&["soil.enabled = true", &ground]);
    let u = inputs(&p, [-3.0, 0.0, 0.0]);
    let (mut first_contact, mut max_depth) = (None, 0.0_f64);
    let mut samples = Vec::new(); // (depth, force)
    let mut energy = 0.0;
    for k in 0..600 {
        let before = edge(&p);
        p.step(DT, &u).unwrap();
        let after = edge(&p);
        let (d, f) = (out(&p, "soil.depth"), out(&p, "soil.force"));
        let fv = [
            out(&p, "soil.force_x"),
            out(&p, "soil.force_y"),
            out(&p, "soil.force_z"),
        ];
        let st = *p.soil_state();
        assert!(st.energy >= energy, "the dissipated energy never falls");
        energy = st.energy;
        if d == 0.0 {
            assert_eq!(f, 0.0, "no force above the ground");
            continue;
        }
        first_contact.get_or_insert(k);
        max_depth = max_depth.max(d);
        if f > 1.0 {
            let moved: f64 = (0..3).map(|i| fv[i] * (after[i] - before[i])).sum();
            assert!(st.power < 0.0, "t {}: power {}", k as f64 * DT, st.power);
            assert!(
                moved < 0.0,
                "t {}: the force opposes the motion",
                k as f64 * DT
            );
            samples.push((d, f));
        }
    }
    let at = |depth: f64| {
        samples
            .iter()
            .find(|(d, _)| *d >= depth)
            .map(|s| s.1)
            .unwrap_or_else(|| panic!("never {depth} m deep (max {max_depth})"))
    };
    for (k, (d, f)) in samples.iter().enumerate().step_by(25) {
        println!("  sample {k}: depth {d:.4} m, force {f:.0} N");
    }
    let forces: Vec<f64> = [0.02, 0.05, 0.10, 0.15].iter().map(|&d| at(d)).collect();
    println!(
        "digging: contact at {:.3} s, max depth {max_depth:.3} m; force at 2/5/10/15 cm: {:.0?} N; \
         energy taken out {energy:.1} J",
        first_contact.unwrap() as f64 * DT,
        forces
    );
    assert!(forces.windows(2).all(|w| w[1] > w[0]), "{forces:?}");
    assert!(energy > 0.0);
}

#[test]
fn soil_energy_is_dissipated_not_created() {
    // hydraulics off, joints free: the links fall into the soil. While the edge slides, the
    // mechanical energy plus what the soil took stays at the start energy (within the
    // integrator's error); over the whole run the mechanical energy never rises above it
    let z0 = edge(&excavator(&[]))[2];
    let ground = format!("ground.height = {}", z0 + 0.05);
    let ov = [
        "mechanics.hydraulics = false",
        "mechanics.joint_limits = false",
        "solver.max_substep = 5e-4",
        "soil.enabled = true",
        &ground,
    ];
    let mut p = excavator(&ov);
    let u = inputs(&p, [0.0; 3]);
    let e0 = p.mechanical_energy();
    let (mut worst, mut rise, mut taken_sliding, mut ke_peak) = (0.0_f64, f64::MIN, 0.0, 0.0_f64);
    let mut stopped = None;
    for k in 0..500 {
        p.step(DT, &u).unwrap();
        let e = p.mechanical_energy();
        let taken = p.soil_state().energy;
        rise = rise.max(e - e0);
        let ke = p.world().kinetic_energy();
        ke_peak = ke_peak.max(ke);
        // the slide ends when the soil has taken 90 % of the peak kinetic energy
        if stopped.is_none() && ke_peak > 100.0 && ke < 0.1 * ke_peak {
            stopped = Some(k);
        }
        if stopped.is_none() {
            worst = worst.max((e + taken - e0).abs());
            taken_sliding = taken;
        }
    }
    let stopped = stopped.expect("the soil stops the fall");
    println!(
        "falling into the soil: braked in {:.3} s (peak kinetic {ke_peak:.1} J); meanwhile the soil \
         takes {taken_sliding:.1} J and |E + E_soil - E0| <= {worst:.2} J ({:.2} %); over 1 s \
         E - E0 <= {rise:.3} J",
        stopped as f64 * DT,
        100.0 * worst / taken_sliding
    );
    assert!(
        taken_sliding > 1000.0,
        "the soil must brake the fall: {taken_sliding}"
    );
    assert!(worst < 0.02 * taken_sliding);
    assert!(rise <= 1e-6 * e0.abs(), "energy created: {rise} J");
}

#[test]
fn collisions_with_the_ground_and_between_links_are_events() {
    // 1. boom down, outside the digging zone: the bucket hits the ground near the tracks
    let mut p = excavator(&[]);
    let u = inputs(&p, [-5.0, 0.0, 0.0]);
    let mut events = Vec::new();
    for _ in 0..1500 {
        p.step(DT, &u).unwrap();
        events.extend(p.collision_events().iter().cloned());
    }
    for e in &events {
        println!("boom down: {e:?}");
    }
    let hit = events
        .iter()
        .find(|e| e.a == "bucket" && e.b == "ground" && e.started)
        .expect("bucket against the ground");
    assert!(
        hit.point[0] < p.params().ground.dig_zone[0],
        "outside the digging zone"
    );
    assert!(hit.depth > 0.0 && hit.time > 0.0);
    assert_eq!(
        out(&p, "collision.count"),
        events.iter().filter(|e| e.started).count() as f64
    );
    assert!(out(&p, "collision.active") >= 1.0);
    assert!(p.active_contacts().contains(&("bucket", "ground")));

    // 2. the same in the reset pose's digging zone is digging, not a collision
    let mut p = excavator(&[]);
    for _ in 0..200 {
        p.step(DT, &inputs(&p, [0.0; 3])).unwrap();
    }
    assert!(edge(&p)[2] < 0.0, "the bucket is in the ground at reset");
    assert_eq!(out(&p, "collision.count"), 0.0);

    // 3. arm fully in: the bucket meets the boom
    let mut p = excavator(&[]);
    let u = inputs(&p, [0.0, 5.0, 0.0]);
    let mut self_hit = None;
    for _ in 0..1500 {
        p.step(DT, &u).unwrap();
        if let Some(e) = p.collision_events().iter().find(|e| e.b == "boom") {
            self_hit.get_or_insert(e.clone());
        }
    }
    let e = self_hit.expect("bucket against the boom");
    println!("arm in: {e:?}");
    assert_eq!(e.a, "bucket");
    assert!(e.started);

    // 4. switched off: no events
    let mut p = excavator(&["collisions.enabled = false"]);
    for _ in 0..1500 {
        p.step(DT, &u).unwrap();
        assert!(p.collision_events().is_empty());
    }
    assert_eq!(out(&p, "collision.count"), 0.0);
}

#[test]
fn bad_soil_and_ground_parameters_name_their_field() {
    use plant_models::ParamDoc;
    let file = crate::common::fixtures().join("excavator.toml");
    for (ov, field, message) in [
        (
            "soil.edge_link = \"bucket_tooth\"",
            "soil.edge_link",
            "link `bucket_tooth` does not exist",
        ),
        (
            "soil.pivot_link = \"arm\"",
            "soil.pivot_link",
            "must be on the same moving body",
        ),
        (
            "ground.dig_zone = [3.0, 2.0]",
            "ground.dig_zone[0]",
            "must be <",
        ),
        ("soil.density = -1.0", "soil.density", "must be > 0"),
        (
            "soil.internal_friction_deg = 75.0",
            "soil.internal_friction_deg",
            "75",
        ),
    ] {
        let doc = ParamDoc::from_file(&file)
            .unwrap()
            .with_overrides(&[ov])
            .unwrap();
        let e = Excavator::from_doc(&doc).unwrap_err();
        println!("{e}");
        assert_eq!(e.field, field, "{ov}: {e}");
        assert!(e.message.contains(message), "{ov}: {e}");
    }
}
