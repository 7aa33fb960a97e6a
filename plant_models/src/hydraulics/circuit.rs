//! One valve-controlled cylinder (amplifier + valve + cylinder + reliefs + make-up valves +
//! friction + stops) and the supply it draws from.
//!
//! # Why an [`Actuator`] and not a plant
//!
//! The same hydraulic axis drives two kinds of mechanics:
//!
//! * the bench rig, where the rod moves a lumped mass: [`crate::bench_cylinder`] integrates
//!   rod position, velocity and both chamber volumes together in one implicit step, using
//!   [`Actuator::hydraulics`] and [`Actuator::rod_force`] (values *and* partial
//!   derivatives);
//! * the excavator, where rigid bodies (rapier) own the motion: the rod length and rate come
//!   from the pin positions, and the cylinder force goes back to the bodies. For that,
//!   [`Actuator::step_with_motion`] advances the chambers over a physics step with the rod
//!   motion prescribed (interpolated linearly between the step's start and end) and
//!   returns the rod force with its stiffness `dF/dx` and damping `dF/dv`, which a
//!   multibody step can use to treat the oil spring implicitly.
//!
//! Nothing in here knows about time except the `dt`/`h` it is handed, and nothing does I/O.
//!
//! # Equations (per actuator)
//!
//! ```text
//! i      = k_a * clamp(u, +-u_max)                                  (amplifier)
//! x_v''  = wn^2 (k_s g_f i + x_off - x_v) - 2 zeta wn x_v'           (spool, exact ZOH)
//! s      = x_v / x_max     (or the stuck position)                   (normalised spool)
//! Q_1    = Q_A(s, p1) - C_t (p1 - p2) - C_e p1 - Q_rv(p1) + Q_ac(p1_free)
//! Q_2    = Q_B(s, p2) + C_t (p1 - p2) - C_e p2 - Q_rv(p2) + Q_ac(p2_free)
//! e1'    = Q_1 - A1 x'         e2' = Q_2 + A2 x'                      (chamber volumes)
//! p_i    = floor(e_i / C_i(x))                                       (pressure, >= 0)
//! F_rod  = A1 p1 - A2 p2 - F_f(x') + F_stop(x, x')                   (force on the rod, +extend)
//! ```
//!
//! See [`valve`](super::valve), [`cylinder`](super::cylinder), [`relief`](super::relief)
//! and [`friction`](super::friction) for each term, its parameters and their sources.

use serde::de::MapAccess;
use serde::{Deserialize, Serialize};

use super::amplifier::{Amplifier, AmplifierParams};
use super::cylinder::{ChamberPressure, Cylinder, CylinderParams};
use super::friction::FrictionParams;
use super::relief::{AntiCavitationParams, AntiCavitationValve, ReliefParams, ReliefValve};
use super::valve::{Metering, Spool, ValveParams};
use crate::config::{Sections, Validator};
use crate::solver::{SingularMatrix, Stage, ros2_step};

/// Supply parameters (`[supply]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SupplyParams {
    /// Supply pressure Ps (ideal pressure source: pump + main relief), Pa. Table 1: 15 MPa.
    pub pressure: f64,
    /// Return (tank) pressure Pr, Pa. Table 1: 0.
    pub return_pressure: f64,
}

impl Default for SupplyParams {
    fn default() -> Self {
        Self {
            pressure: 15e6,
            return_pressure: 0.0,
        }
    }
}

impl SupplyParams {
    /// Checks the parameters (field names relative to the caller's section).
    pub fn validate(&self, v: &mut Validator) {
        v.positive("pressure", self.pressure);
        v.non_negative("return_pressure", self.return_pressure);
        if self.pressure.is_finite() && self.return_pressure.is_finite() {
            v.less_than(
                "return_pressure",
                self.return_pressure,
                self.pressure,
                "supply.pressure",
            );
        }
    }
}

/// Pressures an actuator is connected to, Pa.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Supply {
    /// Supply pressure, Pa.
    pub pressure: f64,
    /// Return pressure, Pa.
    pub return_pressure: f64,
}

impl From<&SupplyParams> for Supply {
    fn from(p: &SupplyParams) -> Self {
        Self {
            pressure: p.pressure,
            return_pressure: p.return_pressure,
        }
    }
}

/// Everything that makes up one valve-controlled cylinder: in a parameter file, one table
/// with the sub-tables `amplifier`, `valve`, `cylinder`, `friction`, `relief` and
/// `anti_cavitation` (all optional, defaulting to the paper's bucket cylinder).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActuatorParams {
    /// Proportional amplifier.
    pub amplifier: AmplifierParams,
    /// Proportional valve.
    pub valve: ValveParams,
    /// Cylinder, chambers, leakage, stops.
    pub cylinder: CylinderParams,
    /// Seal friction.
    pub friction: FrictionParams,
    /// Port relief valves (both chambers).
    pub relief: ReliefParams,
    /// Make-up check valves (both chambers).
    pub anti_cavitation: AntiCavitationParams,
}

impl Sections for ActuatorParams {
    const SECTIONS: &'static [&'static str] = &[
        "amplifier",
        "valve",
        "cylinder",
        "friction",
        "relief",
        "anti_cavitation",
    ];

    fn read_section<'de, A: MapAccess<'de>>(
        &mut self,
        key: &str,
        map: &mut A,
    ) -> Result<(), A::Error> {
        match key {
            "amplifier" => self.amplifier = map.next_value()?,
            "valve" => self.valve = map.next_value()?,
            "cylinder" => self.cylinder = map.next_value()?,
            "friction" => self.friction = map.next_value()?,
            "relief" => self.relief = map.next_value()?,
            "anti_cavitation" => self.anti_cavitation = map.next_value()?,
            other => unreachable!("`{other}` is not in SECTIONS"),
        }
        Ok(())
    }
}

impl ActuatorParams {
    /// Checks every section, with field paths `amplifier.gain`, `cylinder.stroke`, ...
    pub fn validate(&self, v: &mut Validator) {
        v.section("amplifier", |v| self.amplifier.validate(v));
        v.section("valve", |v| self.valve.validate(v));
        v.section("cylinder", |v| self.cylinder.validate(v));
        v.section("friction", |v| self.friction.validate(v));
        v.section("relief", |v| self.relief.validate(v));
        v.section("anti_cavitation", |v| self.anti_cavitation.validate(v));
    }
}

/// Valve and cylinder faults that live inside the actuator (set through
/// [`crate::faults::FaultKind`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorFaults {
    /// Spool frozen at this normalised position (`None`: free).
    pub valve_stuck: Option<f64>,
    /// Spool null offset, normalised (fraction of the stroke).
    pub valve_offset: f64,
    /// Factor on the spool gain (1 = healthy).
    pub valve_gain: f64,
    /// Extra internal leakage conductance, m^3/(s*Pa).
    pub extra_internal_leakage: f64,
    /// Extra external leakage conductance per chamber, m^3/(s*Pa).
    pub extra_external_leakage: f64,
}

impl Default for ActuatorFaults {
    fn default() -> Self {
        Self {
            valve_stuck: None,
            valve_offset: 0.0,
            valve_gain: 1.0,
            extra_internal_leakage: 0.0,
            extra_external_leakage: 0.0,
        }
    }
}

/// Chamber pressures, the chambers' volume rates and their partial derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HydraulicEval {
    /// Cap-side (index 0) and rod-side (1) pressure with partials.
    pub chambers: [ChamberPressure; 2],
    /// `[e1', e2']`, m^3/s.
    pub de: [f64; 2],
    /// `d(e_i')/d(e_j)`, 1/s.
    pub dde_de: [[f64; 2]; 2],
    /// `d(e_i')/dx`, m^2/s.
    pub dde_dx: [f64; 2],
    /// `d(e_i')/dv` = `[-A1, A2]`, m^2.
    pub dde_dv: [f64; 2],
    /// Flow delivered by the valve into each port, m^3/s.
    pub valve_flow: [f64; 2],
    /// Relief flow out of each chamber, m^3/s.
    pub relief_flow: [f64; 2],
    /// Make-up flow into each chamber, m^3/s.
    pub makeup_flow: [f64; 2],
}

/// The force on the rod (positive: extending) and its partial derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RodForce {
    /// `A1 p1 - A2 p2`, N.
    pub pressure_force: f64,
    /// Seal friction opposing motion, N (subtracted in `total`).
    pub friction: f64,
    /// End-stop force, N (positive pushes towards extension).
    pub end_stop: f64,
    /// `pressure_force - friction + end_stop`, N.
    pub total: f64,
    /// d(total)/dx, N/m.
    pub df_dx: f64,
    /// d(total)/dv, N*s/m.
    pub df_dv: f64,
    /// d(total)/d(e_i), N/m^3.
    pub df_de: [f64; 2],
}

/// Rod motion over one step, for [`Actuator::step_with_motion`]: start and end position
/// (m, 0 = fully retracted) and velocity (m/s), interpolated linearly in between.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RodMotion {
    /// Position at the start of the step, m.
    pub x0: f64,
    /// Velocity at the start of the step, m/s.
    pub v0: f64,
    /// Position at the end of the step, m.
    pub x1: f64,
    /// Velocity at the end of the step, m/s.
    pub v1: f64,
}

/// One valve-controlled cylinder. See the [module docs](self).
#[derive(Debug, Clone)]
pub struct Actuator {
    amplifier: Amplifier,
    spool: Spool,
    metering: Metering,
    cylinder: Cylinder,
    friction: FrictionParams,
    relief: ReliefValve,
    makeup: AntiCavitationValve,
    /// Chamber excess volumes `[e1, e2]`, m^3.
    e: [f64; 2],
    faults: ActuatorFaults,
    current: f64,
}

impl Actuator {
    /// An actuator from parameters that passed [`ActuatorParams::validate`], centred spool,
    /// chambers at tank pressure.
    pub fn new(p: &ActuatorParams) -> Self {
        let cylinder = Cylinder::new(&p.cylinder);
        Self {
            amplifier: Amplifier::new(p.amplifier.clone()),
            spool: Spool::new(&p.valve),
            metering: Metering::new(&p.valve),
            friction: p.friction.clone(),
            relief: ReliefValve::new(&p.relief),
            makeup: AntiCavitationValve::new(&p.anti_cavitation, p.cylinder.pressure_floor_width),
            e: [
                cylinder.excess_volume_for(0, 0.0, 0.0),
                cylinder.excess_volume_for(1, 0.0, 0.0),
            ],
            cylinder,
            faults: ActuatorFaults::default(),
            current: 0.0,
        }
    }

    /// The cylinder.
    pub fn cylinder(&self) -> &Cylinder {
        &self.cylinder
    }

    /// The amplifier.
    pub fn amplifier(&self) -> &Amplifier {
        &self.amplifier
    }

    /// The spool.
    pub fn spool(&self) -> &Spool {
        &self.spool
    }

    /// The metering edges.
    pub fn metering(&self) -> &Metering {
        &self.metering
    }

    /// The friction law.
    pub fn friction(&self) -> &FrictionParams {
        &self.friction
    }

    /// The relief valve (same on both chambers).
    pub fn relief(&self) -> &ReliefValve {
        &self.relief
    }

    /// Active valve/cylinder faults.
    pub fn faults(&self) -> &ActuatorFaults {
        &self.faults
    }

    /// Mutable access to the valve/cylinder faults.
    pub fn faults_mut(&mut self) -> &mut ActuatorFaults {
        &mut self.faults
    }

    /// Solenoid current of the last command, A.
    pub fn current(&self) -> f64 {
        self.current
    }

    /// Chamber excess volumes `[e1, e2]`, m^3.
    pub fn chamber_volumes(&self) -> [f64; 2] {
        self.e
    }

    /// Sets the chamber excess volumes, m^3.
    pub fn set_chamber_volumes(&mut self, e: [f64; 2]) {
        self.e = e;
    }

    /// Sets the chambers to pressures `p` (Pa) at rod position `x`.
    pub fn set_pressures(&mut self, p: [f64; 2], x: f64) {
        self.e = [
            self.cylinder.excess_volume_for(0, p[0], x),
            self.cylinder.excess_volume_for(1, p[1], x),
        ];
    }

    /// Chamber pressures `[p1, p2]` at rod position `x`, Pa.
    pub fn pressures(&self, x: f64) -> [f64; 2] {
        [
            self.cylinder.pressure(0, self.e[0], x).p,
            self.cylinder.pressure(1, self.e[1], x).p,
        ]
    }

    /// Centres the spool, clears the current, and sets the chamber pressures that balance
    /// `force` (N, the load pushing the rod in) at rest at `x`, as close as possible to
    /// `level` (Pa). See [`balance_pressures`](Self::balance_pressures).
    pub fn reset(&mut self, x: f64, force: f64, level: f64) {
        self.spool.set_state(0.0, 0.0);
        self.current = 0.0;
        let p = self.balance_pressures(force, level);
        self.set_pressures(p, x);
    }

    /// The chamber pressures closest to `level` (least squares) for which
    /// `A1 p1 - A2 p2 = force`, both >= 0.
    ///
    /// A critical-centre valve at rest does not determine the chamber pressures (they are
    /// whatever was trapped); the least-squares choice puts them near the centred valve's
    /// leakage null when `level = (Ps + Pr)/2`.
    pub fn balance_pressures(&self, force: f64, level: f64) -> [f64; 2] {
        let (a1, a2) = (self.cylinder.cap_area(), self.cylinder.rod_area());
        let lambda = (force - (a1 - a2) * level) / (a1 * a1 + a2 * a2);
        let (p1, p2) = (level + a1 * lambda, level - a2 * lambda);
        if p2 < 0.0 {
            [(force / a1).max(0.0), 0.0]
        } else if p1 < 0.0 {
            [0.0, (-force / a2).max(0.0)]
        } else {
            [p1, p2]
        }
    }

    /// The spool target displacement (m) for a command `u` (V): amplifier, gain fault and
    /// null offset. Also records the current.
    #[inline]
    pub fn command(&mut self, u: f64) -> f64 {
        self.current = self.amplifier.current(u);
        self.spool.gain() * self.faults.valve_gain * self.current
            + self.faults.valve_offset * self.spool.stroke()
    }

    /// Advances the spool by `h` towards `target` (m), unless it is stuck.
    #[inline]
    pub fn advance_spool(&mut self, h: f64, target: f64) {
        match self.faults.valve_stuck {
            None => self.spool.step_to_target(h, target),
            Some(s) => self.spool.set_state(s * self.spool.stroke(), 0.0),
        }
    }

    /// Normalised spool position the metering edges see.
    #[inline]
    pub fn spool_opening(&self) -> f64 {
        self.spool.normalised()
    }

    /// Pressures, volume rates and partials at rod position `x`, velocity `v`, chamber
    /// volumes `e`, normalised spool `s`.
    #[inline]
    pub fn hydraulics(
        &self,
        x: f64,
        v: f64,
        e: [f64; 2],
        s: f64,
        supply: &Supply,
    ) -> HydraulicEval {
        let cyl = &self.cylinder;
        let c1 = cyl.pressure(0, e[0], x);
        let c2 = cyl.pressure(1, e[1], x);
        let (p1, p2) = (c1.p, c2.p);
        let valve = self
            .metering
            .flows(s, supply.pressure, supply.return_pressure, p1, p2);
        let lk = cyl.leakage(
            p1,
            p2,
            self.faults.extra_internal_leakage,
            self.faults.extra_external_leakage,
        );
        let r1 = self.relief.flow(p1);
        let r2 = self.relief.flow(p2);
        let m1 = self.makeup.flow(c1.p_free);
        let m2 = self.makeup.flow(c2.p_free);
        let (a1, a2) = (cyl.cap_area(), cyl.rod_area());
        let q1 = valve.q_a - lk.internal.value - lk.external[0] - r1.value + m1.value;
        let q2 = valve.q_b + lk.internal.value - lk.external[1] - r2.value + m2.value;
        let ct = lk.internal.slope;
        let dq1_dp1 = valve.dqa_dpa - ct - lk.external_slope - r1.slope;
        let dq2_dp2 = valve.dqb_dpb - ct - lk.external_slope - r2.slope;
        let dq1_dp2 = ct;
        let dq2_dp1 = ct;
        HydraulicEval {
            chambers: [c1, c2],
            de: [q1 - a1 * v, q2 + a2 * v],
            dde_de: [
                [
                    dq1_dp1 * c1.dp_de + m1.slope * c1.dpf_de,
                    dq1_dp2 * c2.dp_de,
                ],
                [
                    dq2_dp1 * c1.dp_de,
                    dq2_dp2 * c2.dp_de + m2.slope * c2.dpf_de,
                ],
            ],
            dde_dx: [
                dq1_dp1 * c1.dp_dx + dq1_dp2 * c2.dp_dx + m1.slope * c1.dpf_dx,
                dq2_dp1 * c1.dp_dx + dq2_dp2 * c2.dp_dx + m2.slope * c2.dpf_dx,
            ],
            dde_dv: [-a1, a2],
            valve_flow: [valve.q_a, valve.q_b],
            relief_flow: [r1.value, r2.value],
            makeup_flow: [m1.value, m2.value],
        }
    }

    /// Both chambers' pressures (with partials) at rod position `x` and volumes `e`.
    #[inline]
    pub fn chambers(&self, x: f64, e: [f64; 2]) -> [ChamberPressure; 2] {
        [
            self.cylinder.pressure(0, e[0], x),
            self.cylinder.pressure(1, e[1], x),
        ]
    }

    /// The force on the rod at `x`, `v` with the given chamber pressures (from
    /// [`hydraulics`](Self::hydraulics) or [`chambers`](Self::chambers)).
    #[inline]
    pub fn rod_force(&self, x: f64, v: f64, chambers: &[ChamberPressure; 2]) -> RodForce {
        let cyl = &self.cylinder;
        let (a1, a2) = (cyl.cap_area(), cyl.rod_area());
        let [c1, c2] = *chambers;
        let ff = self.friction.force(v);
        let st = cyl.stop_force(x, v);
        let pressure_force = a1 * c1.p - a2 * c2.p;
        RodForce {
            pressure_force,
            friction: ff.value,
            end_stop: st.force,
            total: pressure_force - ff.value + st.force,
            df_dx: a1 * c1.dp_dx - a2 * c2.dp_dx + st.df_dx,
            df_dv: -ff.slope + st.df_dv,
            df_de: [a1 * c1.dp_de, -a2 * c2.dp_de],
        }
    }

    /// Advances the chambers and spool over `dt` with the rod motion prescribed by `motion`
    /// and the command `u` (V) held, in sub-steps of at most `max_substep`; returns the rod
    /// force at the end of the step. This is the entry point for multibody plants.
    pub fn step_with_motion(
        &mut self,
        dt: f64,
        u: f64,
        supply: &Supply,
        motion: RodMotion,
        max_substep: f64,
    ) -> Result<RodForce, SingularMatrix> {
        let n = substeps(dt, max_substep);
        let h = dt / n as f64;
        let target = self.command(u);
        let at = |t: f64| {
            let f = t / dt;
            (
                motion.x0 + f * (motion.x1 - motion.x0),
                motion.v0 + f * (motion.v1 - motion.v0),
            )
        };
        for k in 0..n {
            let s0 = self.spool_opening();
            self.advance_spool(h, target);
            let s1 = self.spool_opening();
            let (xa, va) = at(k as f64 * h);
            let (xb, vb) = at((k + 1) as f64 * h);
            let mut y = self.e;
            let this = &*self;
            ros2_step(&mut y, h, |stage, y, jac| {
                let (x, v, s) = match stage {
                    Stage::Start => (xa, va, s0),
                    Stage::End => (xb, vb, s1),
                };
                let ev = this.hydraulics(x, v, *y, s, supply);
                if let Some(j) = jac {
                    *j = ev.dde_de;
                }
                ev.de
            })?;
            self.e = y;
        }
        let ch = self.chambers(motion.x1, self.e);
        Ok(self.rod_force(motion.x1, motion.v1, &ch))
    }
}

/// Number of equal sub-steps of at most `max_substep` in `dt` (at least 1). Depends on
/// nothing but the two step sizes, so runs stay deterministic.
pub fn substeps(dt: f64, max_substep: f64) -> usize {
    ((dt / max_substep) * (1.0 - 1e-12)).ceil().max(1.0) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn balance_pressures_satisfy_the_force() {
        let a = Actuator::new(&ActuatorParams::default());
        for &(f, level) in &[(1000.0, 7.5e6), (-20e3, 1e6), (50e3, 1e6), (0.0, 0.0)] {
            let p = a.balance_pressures(f, level);
            assert!(p[0] >= 0.0 && p[1] >= 0.0);
            let got = a.cylinder().cap_area() * p[0] - a.cylinder().rod_area() * p[1];
            assert!((got - f).abs() < 1e-6, "{f}: {got}");
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let mut a = Actuator::new(&ActuatorParams::default());
        a.faults_mut().extra_internal_leakage = 1e-12;
        let sup = Supply {
            pressure: 15e6,
            return_pressure: 0.0,
        };
        let cases = [
            (0.2, 0.05, [4e6, 6e6], 0.1),
            (0.05, -0.3, [0.5e6, 12e6], -0.6),
            (0.39, 0.0, [18e6, 1e5], 0.0),
            (0.3, 0.01, [2e3, 3e6], 0.02),
            (0.3, 0.01, [19e6, 3e6], -0.02),
        ];
        for (x, v, p, s) in cases {
            a.set_pressures(p, x);
            let e = a.chamber_volumes();
            let ev = a.hydraulics(x, v, e, s, &sup);
            let f = a.rod_force(x, v, &ev.chambers);
            for j in 0..2 {
                let he = 1e-4 * e[j].abs().max(1e-9);
                let mut ep = e;
                ep[j] += he;
                let mut em = e;
                em[j] -= he;
                let up = a.hydraulics(x, v, ep, s, &sup);
                let dn = a.hydraulics(x, v, em, s, &sup);
                for i in 0..2 {
                    let fd = (up.de[i] - dn.de[i]) / (2.0 * he);
                    let an = ev.dde_de[i][j];
                    assert!(
                        (fd - an).abs() <= 1e-3 * an.abs() + 1e-9,
                        "de{i}/de{j} at {x},{v},{p:?}: fd {fd} an {an}"
                    );
                }
                let fd = (a.rod_force(x, v, &up.chambers).total
                    - a.rod_force(x, v, &dn.chambers).total)
                    / (2.0 * he);
                assert!(
                    (fd - f.df_de[j]).abs() <= 1e-3 * f.df_de[j].abs(),
                    "dF/de{j} at {x},{v},{p:?}: fd {fd} an {}",
                    f.df_de[j]
                );
            }
            let hx = 1e-7;
            let up = a.hydraulics(x + hx, v, e, s, &sup);
            let dn = a.hydraulics(x - hx, v, e, s, &sup);
            for i in 0..2 {
                let fd = (up.de[i] - dn.de[i]) / (2.0 * hx);
                assert!((fd - ev.dde_dx[i]).abs() <= 1e-3 * ev.dde_dx[i].abs() + 1e-9);
            }
            let fd = (a.rod_force(x + hx, v, &up.chambers).total
                - a.rod_force(x - hx, v, &dn.chambers).total)
                / (2.0 * hx);
            assert!(
                (fd - f.df_dx).abs() <= 1e-3 * f.df_dx.abs() + 1e-3,
                "{fd} {}",
                f.df_dx
            );
        }
    }

    #[test]
    fn blocked_rod_with_open_valve_reaches_supply_and_tank() {
        let mut a = Actuator::new(&ActuatorParams::default());
        let sup = Supply {
            pressure: 15e6,
            return_pressure: 0.0,
        };
        a.reset(0.2, 0.0, 7.5e6);
        let still = RodMotion {
            x0: 0.2,
            v0: 0.0,
            x1: 0.2,
            v1: 0.0,
        };
        for _ in 0..1000 {
            a.step_with_motion(2e-3, 10.0, &sup, still, 1e-3).unwrap();
        }
        let p = a.pressures(0.2);
        assert!((p[0] - 15e6).abs() < 0.05e6, "{p:?}");
        assert!(p[1] < 0.05e6, "{p:?}");
    }
}
