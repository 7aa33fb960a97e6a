//! The `excavator` plant: mechanics, hydraulic coupling, bad input, determinism.

use plant_models::excavator::Excavator;
use plant_models::{ParamDoc, Plant};

use crate::common::fixtures;

/// The excavator from `fixtures/plants/excavator.toml` with `overrides`.
pub fn excavator(overrides: &[&str]) -> Excavator {
    let doc = ParamDoc::from_file(&fixtures().join("excavator.toml"))
        .and_then(|d| d.with_overrides(overrides))
        .unwrap_or_else(|e| panic!("{e}"));
    Excavator::from_doc(&doc).unwrap_or_else(|e| panic!("{e}"))
}

use std::process::Command;

use plant_models::excavator::{ExcavatorParams, NAME};
use plant_models::{ConfigError, Registry, RegistryError};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DT: f64 = crate::common::DT;

/// `excavator_urdf/excavator.urdf`.
pub fn urdf_file() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../excavator_urdf/excavator.urdf")
}

/// The origin (`xyz`, m) of each joint of `excavator_urdf/excavator.urdf` by name, read with
/// urdf-rs: the hand computations' independent source of the geometry.
pub fn urdf_joint_origins() -> impl Fn(&str) -> [f64; 3] {
    let robot = urdf_rs::read_file(urdf_file()).unwrap();
    move |name| {
        let joint = robot.joints.iter().find(|j| j.name == name);
        joint
            .unwrap_or_else(|| panic!("no joint {name}"))
            .origin
            .xyz
            .0
    }
}

fn zeros(p: &Excavator) -> Vec<f64> {
    vec![0.0; p.ports().inputs().len()]
}

fn out(p: &Excavator, name: &str) -> f64 {
    p.output(name).unwrap_or_else(|| panic!("no output {name}"))
}

/// Worst `|E - E0|` and the peak kinetic energy over 2 s of free motion at `substep`.
fn free_motion_energy(substep: &str) -> (f64, f64, f64) {
    // joints free: no hydraulics, no limits, no damping; released from the default pose
    let sub = format!("solver.max_substep = {substep}");
    let mut p = excavator(&[
        "mechanics.hydraulics = false",
        "mechanics.joint_limits = false",
        &sub,
    ]);
    assert_eq!(p.params().mechanics.joint_damping, 0.0);
    let e0 = p.mechanical_energy();
    let (mut worst, mut ke_max) = (0.0_f64, 0.0_f64);
    for _ in 0..1000 {
        p.step(DT, &zeros(&p)).unwrap();
        worst = worst.max((p.mechanical_energy() - e0).abs());
        ke_max = ke_max.max(p.world().kinetic_energy());
    }
    (e0, worst, ke_max)
}

#[test]
fn hydraulics_off_energy_is_conserved() {
    // the coupled ROS2 step: the energy error is second order in the step
    let mut rel = Vec::new();
    for sub in ["1e-3", "5e-4"] {
        let (e0, worst, ke_max) = free_motion_energy(sub);
        println!(
            "hydraulics off, 2 s free motion, {sub} s steps: E0 {e0:.2} J (potential above the \
             ground), peak kinetic {ke_max:.1} J, worst |E - E0| {worst:.2} J = {:.3} % of the peak \
             kinetic energy ({:.3} % of E0)",
            100.0 * worst / ke_max,
            100.0 * worst / e0
        );
        assert!(ke_max > 1000.0, "the links must really move: {ke_max}");
        rel.push(worst / ke_max);
    }
    assert!(rel[1] < 0.01, "within 1 % at 0.5 ms steps");
    assert!(rel[0] < 0.02, "within 2 % at the default 1 ms");
    assert!(rel[1] < 0.7 * rel[0], "the error falls with the step");
}

/// Planar hand computation from the URDF: the torque of gravity about the boom foot pin at
/// joint angles `q`, divided by the boom cylinder's lever arm and piston area.
fn hand_boom_holding_pressure(q: [f64; 3], payload: f64, piston_diameter: f64) -> (f64, f64, f64) {
    let robot = urdf_rs::read_file(urdf_file()).unwrap();
    let link = |n: &str| robot.links.iter().find(|l| l.name == n).unwrap();
    let joint = |n: &str| robot.joints.iter().find(|j| j.name == n).unwrap();
    // side view (x, z); every joint turns about -y: counter-clockwise by q
    let rot = |a: f64, v: [f64; 3]| {
        [
            a.cos() * v[0] - a.sin() * v[2],
            a.sin() * v[0] + a.cos() * v[2],
        ]
    };
    let add = |a: [f64; 2], b: [f64; 2]| [a[0] + b[0], a[1] + b[1]];
    let xz = |v: [f64; 3]| [v[0], v[2]];
    let up = add(xz(joint("swing_joint").origin.xyz.0), [0.0, 0.0]);
    let foot = add(up, xz(joint("boom_joint").origin.xyz.0));
    let a1 = q[0];
    let a2 = a1 + q[1];
    let a3 = a2 + q[2];
    let arm_pin = add(foot, rot(a1, joint("arm_joint").origin.xyz.0));
    let bucket_pin = add(arm_pin, rot(a2, joint("bucket_joint").origin.xyz.0));
    let parts = [
        (link("boom"), foot, a1),
        (link("arm"), arm_pin, a2),
        (link("bucket"), bucket_pin, a3),
    ];
    let g = 9.81;
    let mut torque = 0.0; // about the foot pin, + counter-clockwise (what the cylinder must give)
    for (l, pivot, a) in parts {
        let c = add(pivot, rot(a, l.inertial.origin.xyz.0));
        torque += l.inertial.mass.value * g * (c[0] - foot[0]);
    }
    let c = add(bucket_pin, rot(a3, [0.3, 0.0, -0.1]));
    torque += payload * g * (c[0] - foot[0]);
    let base = add(up, xz(joint("boom_cyl_base_pin_joint").origin.xyz.0));
    let rod = add(foot, rot(a1, joint("boom_cyl_rod_pin_joint").origin.xyz.0));
    let (dx, dz) = (rod[0] - base[0], rod[1] - base[1]);
    let lever = ((foot[0] - base[0]) * dz - (foot[1] - base[1]) * dx).abs() / dx.hypot(dz);
    let area = std::f64::consts::PI / 4.0 * piston_diameter * piston_diameter;
    (torque / lever / area, torque, lever)
}

#[test]
fn boom_holding_pressure_matches_the_hand_computation() {
    // rod side vented at reset and closed chambers (no leakage): the cap side alone holds
    let ov = [
        "initial.pressure_level = 0.0",
        "payload.mass = 100.0",
        "cylinders.boom.cylinder.internal_leakage = 0.0",
        "cylinders.boom.valve.edge_leakage = 0.0",
    ];
    let mut p = excavator(&ov);
    let n = 1000;
    let (mut p_cap, mut p_rod, mut vmax) = (0.0, 0.0, 0.0_f64);
    for k in 0..n {
        p.step(DT, &zeros(&p)).unwrap();
        if k >= n / 2 {
            p_cap += out(&p, "boom.pressure_cap") / (n / 2) as f64;
            p_rod += out(&p, "boom.pressure_rod") / (n / 2) as f64;
            vmax = vmax.max(out(&p, "boom.velocity").abs());
        }
    }
    let q = [
        out(&p, "boom_joint.angle"),
        out(&p, "arm_joint.angle"),
        out(&p, "bucket_joint.angle"),
    ];
    let d = p.params().cylinders["boom"].cylinder.piston_diameter;
    let (hand, torque, lever) = hand_boom_holding_pressure(q, 100.0, d);
    let err = (p_cap - hand) / hand;
    println!(
        "boom held 2 s, valve centred, 100 kg payload: cap {:.4} MPa, rod {:.4} MPa, |v| <= {:.2e} m/s; \
         hand: torque {torque:.1} N m / lever {lever:.4} m / area = {:.4} MPa; error {:+.3} %",
        p_cap / 1e6,
        p_rod / 1e6,
        vmax,
        hand / 1e6,
        100.0 * err
    );
    assert!(vmax < 1e-3, "the boom must be held still");
    assert!(err.abs() < 0.02);
}

#[test]
fn urdf_passes_check_urdf() {
    let out = match Command::new("check_urdf").arg(urdf_file()).output() {
        Ok(o) => o,
        Err(e) => panic!(
            "`check_urdf` is not on PATH ({e}): it is in the Debian package liburdfdom-tools, \
             which scripts/test installs (apt-get install liburdfdom-tools)"
        ),
    };
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "check_urdf failed: {stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("Successfully Parsed XML"));
    assert!(stdout.contains("root Link: base_link"));
    for link in [
        "boom",
        "arm",
        "bucket",
        "boom_cyl_base_pin",
        "bucket_cyl_rod_pin",
    ] {
        assert!(stdout.contains(link), "{link}");
    }
}

#[test]
fn urdf_inertias_are_those_of_the_boxes() {
    // each inertia in the URDF is a solid box of the link's mass: compare with parry3d
    use parry3d_f64::math::Vector;
    use parry3d_f64::shape::{Cuboid, Shape};
    let robot = urdf_rs::read_file(urdf_file()).unwrap();
    for l in robot.links.iter().filter(|l| l.inertial.mass.value > 0.0) {
        let urdf_rs::Geometry::Box { size } = &l.collision[0].geometry else {
            panic!("{}: a box", l.name)
        };
        let [a, b, c] = size.0;
        let m = l.inertial.mass.value;
        let mp =
            Cuboid::new(Vector::new(a / 2.0, b / 2.0, c / 2.0)).mass_properties(m / (a * b * c));
        let pi = mp.principal_inertia();
        let i = &l.inertial.inertia;
        for (got, want) in [(i.ixx, pi.x), (i.iyy, pi.y), (i.izz, pi.z)] {
            assert!(
                (got - want).abs() < 1e-3 * want,
                "{}: {got} vs {want}",
                l.name
            );
        }
        assert_eq!(
            l.inertial.origin.xyz.0, l.collision[0].origin.xyz.0,
            "{}",
            l.name
        );
        println!(
            "{}: {m} kg, box {a} x {b} x {c} m, I = {pi:.4?} kg m^2 (parry3d)",
            l.name
        );
    }
}

fn bad(name: &str) -> ConfigError {
    let path = fixtures().join("bad").join(name);
    match Registry::with_builtins().create_from_file(NAME, Some(&path), &[] as &[&str]) {
        Err(RegistryError::Config(e)) => e,
        Err(e) => panic!("{name}: {e}"),
        Ok(_) => panic!("{name} was accepted"),
    }
}

#[test]
fn bad_input_names_the_file_and_the_field() {
    let cases = [
        (
            "excavator_missing_link.toml",
            "excavator_missing_link.urdf",
            Some(121),
            "joint[arm_joint].child",
            "link `forearm` does not exist",
        ),
        (
            "excavator_negative_mass.toml",
            "excavator_negative_mass.urdf",
            Some(78),
            "link[boom].inertial.mass",
            "must be a finite number >= 0, got -200",
        ),
        (
            "excavator_unknown_pin_link.toml",
            "excavator_unknown_pin_link.toml",
            Some(5),
            "cylinders.arm.rod_pin",
            "link `arm_cyl_rod_pim` does not exist",
        ),
        (
            "excavator_stroke_too_long.toml",
            "excavator_stroke_too_long.toml",
            Some(6),
            "cylinders.bucket.cylinder.stroke",
            "longer than the geometry allows",
        ),
        (
            "excavator_negative_payload.toml",
            "excavator_negative_payload.toml",
            Some(4),
            "payload.mass",
            "must be >= 0, got -50",
        ),
    ];
    for (fixture, file, line, field, message) in cases {
        let e = bad(fixture);
        println!("{e}");
        assert!(e.file.ends_with(file), "{fixture}: file {}", e.file);
        assert_eq!(e.line, line, "{fixture}: {e}");
        assert_eq!(e.field, field, "{fixture}: {e}");
        assert!(e.message.contains(message), "{fixture}: {e}");
    }
    // a stroke the URDF limits do not follow is refused in the URDF, naming the joint
    let e = Excavator::from_doc(
        &ParamDoc::from_file(&fixtures().join("excavator.toml"))
            .unwrap()
            .with_overrides(&["cylinders.boom.cylinder.stroke = 0.50"])
            .unwrap(),
    )
    .unwrap_err();
    println!("{e}");
    assert!(
        e.file.ends_with("excavator.urdf") && e.field == "joint[boom_joint].limit",
        "{e}"
    );
    assert!(
        e.message.contains("lower=\"-0.9637\" upper=\"0.9706\""),
        "{e}"
    );
}

#[test]
fn the_fixture_file_is_the_built_in_defaults() {
    let doc = ParamDoc::from_file(&fixtures().join("excavator.toml")).unwrap();
    let mut from_file: ExcavatorParams = doc.deserialize().unwrap();
    assert_eq!(
        from_file.urdf.as_deref(),
        Some("../../excavator_urdf/excavator.urdf")
    );
    from_file.urdf = None;
    assert_eq!(from_file, ExcavatorParams::default());
    // and the registry builds it from the built-in defaults (embedded URDF)
    let p = Registry::with_builtins()
        .create(NAME, &ParamDoc::defaults())
        .unwrap();
    assert_eq!(p.ports().inputs().len(), 6);
    assert_eq!(p.ports().outputs().len(), 29);
}

/// Random valve commands in [-10, 10] V, each held 0.05-0.5 s, and random external forces.
fn random_inputs(seed: u64, steps: usize, n_cyl: usize) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut u = vec![0.0; 2 * n_cyl];
    let mut hold = vec![0usize; n_cyl];
    (0..steps)
        .map(|_| {
            for c in 0..n_cyl {
                if hold[c] == 0 {
                    u[2 * c] = rng.random_range(-10.0..10.0);
                    u[2 * c + 1] = rng.random_range(-3000.0..3000.0);
                    hold[c] = rng.random_range(25..250);
                }
                hold[c] -= 1;
            }
            u.clone()
        })
        .collect()
}

fn run(p: &mut Excavator, inputs: &[Vec<f64>]) -> Vec<Vec<f64>> {
    inputs
        .iter()
        .map(|u| {
            p.step(DT, u).unwrap();
            p.outputs().to_vec()
        })
        .collect()
}

#[test]
fn random_valve_inputs_stay_physical_and_runs_are_bit_identical() {
    let inputs = random_inputs(7, 5000, 3); // 10 s
    let mut p = excavator(&[]);
    let a = run(&mut p, &inputs);
    let strokes: Vec<f64> = p.cylinders().map(|c| c.stroke).collect();
    let relief = p.params().cylinders["boom"].relief.cracking_pressure;
    let (mut xmin, mut xmax, mut pmax) = (vec![f64::MAX; 3], vec![f64::MIN; 3], 0.0_f64);
    let mut hits = [0usize; 2];
    for o in &a {
        assert!(o.iter().all(|v| v.is_finite()));
        for c in 0..3 {
            xmin[c] = xmin[c].min(o[6 * c]);
            xmax[c] = xmax[c].max(o[6 * c]);
            pmax = pmax.max(o[6 * c + 2]).max(o[6 * c + 3]);
            hits[0] += usize::from(o[6 * c] < 1e-3);
            hits[1] += usize::from(o[6 * c] > strokes[c] - 1e-3);
        }
    }
    println!(
        "10 s of random commands: rods min {:.2?} mm, max {:.2?} mm (strokes {:?} mm), peak pressure \
         {:.2} MPa (relief cracks at {:.1}), samples at the stops: {hits:?}",
        xmin.iter().map(|x| x * 1e3).collect::<Vec<_>>(),
        xmax.iter().map(|x| x * 1e3).collect::<Vec<_>>(),
        strokes.iter().map(|x| x * 1e3).collect::<Vec<_>>(),
        pmax / 1e6,
        relief / 1e6
    );
    for c in 0..3 {
        assert!(
            xmin[c] > -1e-3 && xmax[c] < strokes[c] + 1e-3,
            "cylinder {c}"
        );
    }
    assert!(pmax < relief + 3e6);
    assert!(hits[0] + hits[1] > 0, "the end stops should be exercised");
    // same inputs after a reset, and in a fresh plant: bit for bit
    p.reset();
    let b = run(&mut p, &inputs);
    let c = run(&mut excavator(&[]), &inputs);
    let bits = |r: &Vec<Vec<f64>>| r.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(bits(&a), bits(&c));
    println!(
        "{} values bit-identical over three runs",
        a.len() * a[0].len()
    );
}

#[test]
fn halving_the_step_changes_a_5s_trajectory_by_less_than_10_um() {
    // 5 s of sines on all three valves, a steady external force on the bucket
    let inputs: Vec<Vec<f64>> = (0..2500)
        .map(|k| {
            let t = k as f64 * DT;
            let s = |f: f64, a: f64| a * (std::f64::consts::TAU * f * t).sin();
            vec![s(0.5, 4.0), 0.0, s(0.7, -3.0), 0.0, s(1.1, 5.0), 1000.0]
        })
        .collect();
    let default = ExcavatorParams::default().solver.max_substep;
    let traj = |sub: f64| {
        run(
            &mut excavator(&[&format!("solver.max_substep = {sub:e}")]),
            &inputs,
        )
    };
    let (a, b, c) = (traj(default), traj(default / 2.0), traj(default / 4.0));
    let diff = |x: &Vec<Vec<f64>>, y: &Vec<Vec<f64>>, k: usize| {
        x.iter()
            .zip(y)
            .flat_map(|(u, v)| (0..3).map(move |i| (u[6 * i + k] - v[6 * i + k]).abs()))
            .fold(0.0, f64::max)
    };
    let (d1, d2) = (diff(&a, &b, 0), diff(&b, &c, 0));
    let dp = diff(&a, &b, 2).max(diff(&a, &b, 3));
    let range: Vec<[f64; 2]> = (0..3)
        .map(|i| {
            a.iter().fold([f64::MAX, f64::MIN], |[lo, hi], o| {
                [lo.min(o[6 * i]), hi.max(o[6 * i])]
            })
        })
        .collect();
    println!(
        "5 s open loop, rods in {:.1?} mm: max rod difference {default:e} s vs {:e} s sub-steps \
         {:.3e} mm, halved again {:.3e} mm (observed order {:.2}); max pressure difference {:.3} kPa",
        range
            .iter()
            .map(|r| [r[0] * 1e3, r[1] * 1e3])
            .collect::<Vec<_>>(),
        default / 2.0,
        d1 * 1e3,
        d2 * 1e3,
        (d1 / d2).log2(),
        dp / 1e3
    );
    // the rods really travel (not a trajectory that converges trivially)
    assert!(range.iter().all(|r| r[1] - r[0] > 0.05), "{range:?}");
    assert!(d1 < 1e-5, "max rod difference {d1} m");
}

#[test]
fn joint_space_dynamics_agree_with_rapier() {
    // the plant's M(q) and bias b(q, q') against rapier's own multibody step: one tiny
    // rapier step from the same state gives q'' = M^-1 (-b) (no forces, no damping)
    use plant_models::multibody::{
        MultibodyModel, MultibodyWorld, TreeDynamics, TreeState, WorldOptions,
    };
    use rapier3d_f64::math::Vector;
    let text = std::fs::read_to_string(urdf_file()).unwrap();
    let model =
        MultibodyModel::from_urdf_text("excavator.urdf", &text, &["swing_joint".to_owned()])
            .unwrap();
    let g = Vector::new(0.0, 0.0, -9.81);
    let dy = TreeDynamics::new(&model, g);
    let opts = WorldOptions {
        joint_limits: false,
        limit_margin: 0.0,
        joint_damping: 0.0,
    };
    let n = model.joints.len();
    let mut worst = [0.0_f64; 3];
    for (q, qd) in [
        ([0.3, -1.2, 0.4], [0.0, 0.0, 0.0]),
        ([-0.5, -2.0, 1.0], [0.8, -1.5, 2.5]),
        ([0.9, -0.7, -0.9], [-2.0, 3.0, -4.0]),
    ] {
        let mut st = TreeState::default();
        dy.kinematics(&q, &qd, &mut st);
        let mut world = MultibodyWorld::new(&model, g, opts, &q);
        world.set_state(&q, &st);
        for b in 1..model.bodies.len() {
            let (mine, rapier) = (st.pose[b], world.pose(b));
            for p in [Vector::ZERO, Vector::X, Vector::Y, Vector::Z] {
                let d = mine.transform_point(p) - rapier.transform_point(p);
                worst[0] = worst[0].max(d.length());
            }
        }
        let mut m = vec![0.0; n * n];
        dy.mass_matrix(&st, &mut m);
        let ke = 0.5
            * (0..n)
                .map(|i| (0..n).map(|j| qd[i] * m[i * n + j] * qd[j]).sum::<f64>())
                .sum::<f64>();
        worst[1] = worst[1].max((ke - world.kinetic_energy()).abs() / ke.max(1.0));
        // q'' by hand: M q'' = -b
        let mut b = vec![0.0; n];
        dy.bias(&st, &mut b);
        let mut perm = vec![0; n];
        plant_models::solver::lu_factor(&mut m, n, &mut perm).unwrap();
        let mut qdd: Vec<f64> = b.iter().map(|x| -x).collect();
        plant_models::solver::lu_solve(&m, n, &perm, &mut qdd);
        let h = 1e-7;
        world.step(h);
        for k in 0..n {
            let rapier = (world.joint_velocity(k) - qd[k]) / h;
            worst[2] = worst[2].max((rapier - qdd[k]).abs() / (1.0 + qdd[k].abs()));
        }
        println!(
            "q {q:?}, q' {q_dot:?}: q'' {qdd:.4?} (rapier's step agrees)",
            q_dot = qd
        );
    }
    println!(
        "vs rapier: poses within {:.1e} m/rad, kinetic energy {:.1e} relative, q'' {:.1e} relative",
        worst[0], worst[1], worst[2]
    );
    assert!(
        worst[0] < 1e-9 && worst[1] < 1e-9 && worst[2] < 1e-3,
        "{worst:?}"
    );
}

#[test]
fn workspace_of_the_stroke_limited_joints() {
    // the bucket tip over the joint ranges the strokes give (planar, from the URDF frames)
    let p = excavator(&[]);
    let m = p.model();
    let ranges: Vec<[f64; 2]> = p.cylinders().map(|c| c.joint_range()).collect();
    let frame = |l: &str| m.frames[l];
    let tip = frame("bucket_tip");
    assert_eq!(m.bodies[tip.body].name, "bucket");
    let o = urdf_joint_origins();
    let foot = [o("boom_joint")[0], o("swing_joint")[2] + o("boom_joint")[2]];
    let (l1, l2, l3) = (
        o("arm_joint")[0],
        o("bucket_joint")[0],
        tip.pose.translation.x,
    );
    let n = 60;
    let (mut depth, mut height, mut reach) = (0.0_f64, 0.0_f64, 0.0_f64);
    let at = |r: [f64; 2], i: usize| r[0] + (r[1] - r[0]) * i as f64 / n as f64;
    for i in 0..=n {
        for j in 0..=n {
            for k in 0..=n {
                let a1 = at(ranges[0], i);
                let a2 = a1 + at(ranges[1], j);
                let a3 = a2 + at(ranges[2], k);
                let x = foot[0] + l1 * a1.cos() + l2 * a2.cos() + l3 * a3.cos();
                let z = foot[1] + l1 * a1.sin() + l2 * a2.sin() + l3 * a3.sin();
                depth = depth.min(z);
                height = height.max(z);
                if z.abs() < 0.05 {
                    reach = reach.max(x);
                }
            }
        }
    }
    println!(
        "joint ranges {:.4?} rad; bucket tip: dig depth {:.2} m, reach at ground {:.2} m (from \
         the swing axis), highest point {:.2} m",
        ranges, -depth, reach, height
    );
    assert!((2.2..2.8).contains(&-depth), "dig depth {depth}");
    assert!((3.5..4.3).contains(&reach), "reach {reach}");
}
