//! The [`Plant`] impl: reset to the static balance, the step (spools exact, one ROS2 step
//! of the coupled state per sub-step, soil before and after), and the physical faults.

use crate::faults::{FaultClass, FaultError, FaultKind, FaultTargetSpec};
use crate::hydraulics::RodForce;
use crate::hydraulics::circuit::substeps;
use crate::multibody::MultibodyWorld;
use crate::plant::{Plant, PortSpec, StepError};

use super::contact::SoilState;
use super::equations::Rhs;
use super::geometry::cylinder_kin;
use super::{Excavator, NAME};

impl Excavator {
    /// The coupled state after a step: the cylinders' outputs, the actuators' chamber
    /// volumes, and rapier's bodies.
    fn finish_state(&mut self) {
        self.current_kinematics();
        let hyd = self.params.mechanics.hydraulics;
        let n = self.dynamics.dofs();
        for (c, cyl) in self.cyls.iter_mut().enumerate() {
            let k = cylinder_kin(&cyl.geo, &self.sc.st, self.rod_distal[c]);
            let e = [self.y[2 * n + 2 * c], self.y[2 * n + 2 * c + 1]];
            cyl.x = k.l - cyl.geo.closed_length;
            cyl.v = k.jac * self.y[n + cyl.geo.joint];
            cyl.act.set_chamber_volumes(e);
            cyl.force = if hyd {
                let ch = cyl.act.chambers(cyl.x, e);
                cyl.act.rod_force(cyl.x, cyl.v, &ch)
            } else {
                RodForce::default()
            };
        }
        self.world.set_state(&self.y[..n], &self.sc.st);
    }
}

impl Plant for Excavator {
    fn type_name(&self) -> &str {
        NAME
    }

    fn ports(&self) -> &PortSpec {
        &self.ports
    }

    fn reset(&mut self) {
        self.world = MultibodyWorld::new(&self.model, self.gravity, self.opts, &self.initial_q);
        self.time = 0.0;
        self.f_ext.fill(0.0);
        self.faults
            .clear_all(self.cyls.iter_mut().map(|c| &mut c.act));
        self.soil_state = SoilState::default();
        self.events.clear();
        self.event_count = 0;
        for p in &mut self.pairs {
            p.active = false;
        }
        let n = self.dynamics.dofs();
        self.y.fill(0.0);
        self.y[..n].copy_from_slice(&self.initial_q);
        let tau = self.gravity_torques();
        let level = self
            .params
            .initial
            .pressure_level
            .unwrap_or(0.5 * (self.supply.pressure + self.supply.return_pressure));
        self.current_kinematics();
        for (i, c) in self.cyls.iter_mut().enumerate() {
            let k = cylinder_kin(&c.geo, &self.sc.st, self.rod_distal[i]);
            let x = k.l - c.geo.closed_length;
            // static balance: J F + tau_g = 0 at the cylinder's joint
            let hold = -tau[c.geo.joint] / k.jac;
            c.act.reset(x, hold, level);
            let e = c.act.chamber_volumes();
            self.y[2 * n + 2 * i] = e[0];
            self.y[2 * n + 2 * i + 1] = e[1];
        }
        self.finish_state();
        self.update_outputs();
    }

    fn step(&mut self, dt: f64, inputs: &[f64]) -> Result<(), StepError> {
        self.ports.check_inputs(inputs)?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(StepError::BadTimeStep(dt));
        }
        let hyd = self.params.mechanics.hydraulics;
        let soil = self.params.soil.enabled;
        let supply = self.supply();
        let n = substeps(dt, self.params.solver.max_substep);
        let h = dt / n as f64;
        for (i, f) in self.f_ext.iter_mut().enumerate() {
            *f = inputs[2 * i + 1];
        }
        let targets: Vec<f64> = self
            .cyls
            .iter_mut()
            .enumerate()
            .map(|(i, c)| c.act.command(inputs[2 * i]))
            .collect();
        let mut y = std::mem::take(&mut self.y);
        let mut sc = std::mem::take(&mut self.sc);
        for _ in 0..n {
            for (c, cyl) in self.cyls.iter_mut().enumerate() {
                let s0 = cyl.act.spool_opening();
                cyl.act.advance_spool(h, targets[c]);
                self.spool[c] = [s0, cyl.act.spool_opening()];
            }
            if soil {
                self.y = y;
                self.sc = sc;
                self.apply_soil(h);
                y = std::mem::take(&mut self.y);
                sc = std::mem::take(&mut self.sc);
            }
            let rhs = Rhs {
                dynamics: &self.dynamics,
                cyls: &self.cyls,
                rod_distal: &self.rod_distal,
                supply,
                hydraulics: hyd,
                spool: &self.spool,
                f_ext: &self.f_ext,
                tau_held: &self.tau_soil,
                damping: self.params.mechanics.joint_damping,
                limits: &self.limits,
            };
            let res = self.ros2.step(&mut y, h, |stage, y, jac, f| {
                rhs.eval(stage, y, jac, f, &mut sc)
            });
            if let Err(source) = res {
                self.y = y;
                self.sc = sc;
                return Err(StepError::Solver {
                    time: self.time,
                    source,
                });
            }
            if soil {
                self.y = y;
                self.sc = sc;
                self.account_soil(h);
                y = std::mem::take(&mut self.y);
                sc = std::mem::take(&mut self.sc);
            }
        }
        self.y = y;
        self.sc = sc;
        if !self.y.iter().all(|v| v.is_finite()) {
            return Err(StepError::NonFiniteState { time: self.time });
        }
        self.time += dt;
        self.finish_state();
        if self.params.collisions.enabled {
            self.detect_collisions();
        }
        self.update_outputs();
        if !self.outputs.iter().all(|v| v.is_finite()) {
            return Err(StepError::NonFiniteState {
                time: self.time - dt,
            });
        }
        Ok(())
    }

    fn outputs(&self) -> &[f64] {
        &self.outputs
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn fault_targets(&self) -> Vec<FaultTargetSpec> {
        self.faults.targets()
    }

    fn set_fault(&mut self, target: &str, kind: FaultKind) -> Result<(), FaultError> {
        let acts = self.cyls.iter_mut().map(|c| &mut c.act);
        self.faults.set(acts, target, kind)
    }

    fn clear_fault(&mut self, target: &str, class: FaultClass) -> Result<bool, FaultError> {
        let acts = self.cyls.iter_mut().map(|c| &mut c.act);
        self.faults.clear(acts, target, class)
    }

    fn clear_all_faults(&mut self) {
        self.faults
            .clear_all(self.cyls.iter_mut().map(|c| &mut c.act));
    }

    fn active_faults(&self) -> Vec<(String, FaultKind)> {
        self.faults.active(self.cyls.iter().map(|c| &c.act))
    }

    fn reseed(&mut self, seed: u64) {
        self.params.seed = seed;
    }

    fn seed(&self) -> u64 {
        self.params.seed
    }
}
