//! A third-party plant, registered next to the built-in ones: a single boom link lifted by
//! the crate's hydraulic actuator, the way a rigid-body excavator reuses the hydraulics.
//!
//! ```text
//! cargo run -p plant_models --example custom_plant
//! ```
//!
//! The link (mass `m`, length `L`, inertia `m L^2 / 3` about its pivot) pivots at the
//! origin; the cylinder is pinned to the ground at `base` and to the link at distance `r`
//! from the pivot. From the link angle the example computes the cylinder length and rate,
//! hands them to [`Actuator::step_with_motion`] and turns the returned rod force into a
//! torque (`F * dl/dtheta`). Everything plant-specific is in this file: ports, parameters
//! (TOML with `deny_unknown_fields`), the mechanics. Sensor faults come from the registry's
//! layer for free.

use plant_models::config::Validator;
use plant_models::hydraulics::{Actuator, ActuatorParams, RodMotion, Supply, SupplyParams};
use plant_models::{ConfigError, FaultKind, ParamDoc, Plant, PortSpec, Registry, StepError, Unit};
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct BoomParams {
    /// Link mass, kg.
    mass: f64,
    /// Link length, m.
    length: f64,
    /// Cylinder base pin (x, y), m, in the pivot frame.
    base: [f64; 2],
    /// Distance of the rod pin from the pivot along the link, m.
    rod_pin: f64,
    /// Initial link angle, rad.
    initial_angle: f64,
    #[serde(default)]
    supply: SupplyParams,
    #[serde(default)]
    actuator: ActuatorParams,
}

struct SingleBoom {
    p: BoomParams,
    ports: PortSpec,
    act: Actuator,
    supply: Supply,
    l_min: f64,
    theta: f64,
    omega: f64,
    force: f64,
    t: f64,
    out: [f64; 4],
}

impl SingleBoom {
    fn from_doc(doc: &ParamDoc) -> Result<Self, ConfigError> {
        let p: BoomParams = doc.deserialize()?;
        let mut v = Validator::new();
        v.positive("mass", p.mass);
        v.positive("length", p.length);
        v.positive("rod_pin", p.rod_pin);
        v.section("supply", |v| p.supply.validate(v));
        v.section("actuator", |v| p.actuator.validate(v));
        v.finish().map_err(|e| doc.field_error(e))?;
        let ports = PortSpec::new()
            .input(
                "boom.valve_command",
                Unit::Volt,
                "boom valve command, + lifts",
                Some((-10.0, 10.0)),
            )
            .and_then(|s| {
                s.output(
                    "boom.angle",
                    Unit::Radian,
                    "link angle above horizontal",
                    None,
                )
            })
            .and_then(|s| s.output("boom.position", Unit::Metre, "cylinder rod position", None))
            .and_then(|s| s.output("boom.pressure_cap", Unit::Pascal, "cap-side pressure", None))
            .and_then(|s| s.output("boom.pressure_rod", Unit::Pascal, "rod-side pressure", None))
            .expect("distinct ports");
        let act = Actuator::new(&p.actuator);
        let mut s = Self {
            l_min: 0.0,
            supply: Supply::from(&p.supply),
            act,
            ports,
            theta: 0.0,
            omega: 0.0,
            force: 0.0,
            t: 0.0,
            out: [0.0; 4],
            p,
        };
        // the retracted length: the cylinder at the lowest angle we allow (-0.3 rad)
        s.l_min = s.length(-0.3).0;
        s.reset();
        Ok(s)
    }

    /// Cylinder pin-to-pin length and dl/dtheta at angle `th`.
    fn length(&self, th: f64) -> (f64, f64) {
        let (px, py) = (self.p.rod_pin * th.cos(), self.p.rod_pin * th.sin());
        let (dx, dy) = (px - self.p.base[0], py - self.p.base[1]);
        let l = dx.hypot(dy);
        let (dpx, dpy) = (-self.p.rod_pin * th.sin(), self.p.rod_pin * th.cos());
        (l, (dx * dpx + dy * dpy) / l)
    }

    fn gravity_torque(&self, th: f64) -> f64 {
        -self.p.mass * 9.81 * 0.5 * self.p.length * th.cos()
    }

    fn inertia(&self) -> f64 {
        self.p.mass * self.p.length * self.p.length / 3.0
    }

    fn update_outputs(&mut self) {
        let x = self.length(self.theta).0 - self.l_min;
        let pr = self.act.pressures(x);
        self.out = [self.theta, x, pr[0], pr[1]];
    }
}

impl Plant for SingleBoom {
    fn type_name(&self) -> &str {
        "single_boom"
    }
    fn ports(&self) -> &PortSpec {
        &self.ports
    }
    fn reset(&mut self) {
        self.theta = self.p.initial_angle;
        self.omega = 0.0;
        self.t = 0.0;
        let (l, dl) = self.length(self.theta);
        // the rod force that holds the link still: F * dl/dtheta = -gravity torque
        self.force = -self.gravity_torque(self.theta) / dl;
        self.act
            .reset(l - self.l_min, -self.force, 0.5 * self.supply.pressure);
        self.update_outputs();
    }
    fn step(&mut self, dt: f64, inputs: &[f64]) -> Result<(), StepError> {
        self.ports.check_inputs(inputs)?;
        // staggered coupling in 4 sub-steps: mechanics with the last force (symplectic
        // Euler), then the hydraulics along that motion, which returns the next force
        let n = 4;
        let h = dt / n as f64;
        for _ in 0..n {
            let (l0, dl0) = self.length(self.theta);
            let alpha = (self.force * dl0 + self.gravity_torque(self.theta)) / self.inertia();
            let omega1 = self.omega + h * alpha;
            let theta1 = self.theta + h * omega1;
            let (l1, dl1) = self.length(theta1);
            let motion = RodMotion {
                x0: l0 - self.l_min,
                v0: dl0 * self.omega,
                x1: l1 - self.l_min,
                v1: dl1 * omega1,
            };
            let f = self
                .act
                .step_with_motion(h, inputs[0], &self.supply, motion, 1e-3)
                .map_err(|source| StepError::Solver {
                    time: self.t,
                    source,
                })?;
            self.force = f.total;
            self.theta = theta1;
            self.omega = omega1;
        }
        self.t += dt;
        self.update_outputs();
        Ok(())
    }
    fn outputs(&self) -> &[f64] {
        &self.out
    }
    fn time(&self) -> f64 {
        self.t
    }
}

const PARAMS: &str = r#"
mass = 200.0                # kg, a mini-excavator boom
length = 1.9                # m
base = [0.25, -0.45]        # m, cylinder base pin below and in front of the pivot
rod_pin = 0.8               # m along the link
initial_angle = 0.2         # rad

[actuator.cylinder]
piston_diameter = 0.070
rod_diameter = 0.040
stroke = 0.6
"#;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut registry = Registry::with_builtins();
    registry.register(
        "single_boom",
        "one boom link lifted by a hydraulic cylinder",
        |doc| Ok(Box::new(SingleBoom::from_doc(doc)?)),
    )?;
    println!("registered plants: {:?}", registry.names());

    let doc = ParamDoc::from_text("single_boom.toml", PARAMS)?;
    let mut plant = registry.create("single_boom", &doc)?;
    print!("{}", plant.ports());

    // hold for 0.5 s, lift at 3 V for 1 s, hold again; a biased angle sensor from 1 s on
    for k in 0..1000 {
        if k == 500 {
            plant.set_fault("boom.angle", FaultKind::Bias { bias: 0.01 })?;
        }
        let u = if (250..750).contains(&k) { 3.0 } else { 0.0 };
        plant.step(0.002, &[u])?;
        if k % 100 == 99 {
            let (m, t) = (plant.outputs(), plant.true_outputs());
            println!(
                "t = {:.1} s  angle {:.4} rad (sensor {:.4})  rod {:.1} mm  p_cap {:.2} MPa  p_rod {:.2} MPa",
                plant.time(),
                t[0],
                m[0],
                t[1] * 1e3,
                t[2] / 1e6,
                t[3] / 1e6
            );
        }
    }

    // a bad parameter is reported with the file, line and field
    let bad = ParamDoc::from_text(
        "single_boom.toml",
        PARAMS.replace("mass = 200.0", "mass = -200.0"),
    )?;
    if let Err(e) = registry.create("single_boom", &bad) {
        println!("bad parameters: {e}");
    }
    Ok(())
}
