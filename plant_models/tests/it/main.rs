//! The plant_models integration tests: one binary, one module per property.
//!
//! Each test computes the quantity it checks from a simulation of the real model and prints
//! it (`cargo test -p plant_models --test it -- --nocapture` shows the numbers).

mod common;

mod config_errors;
mod convergence;
mod determinism;
mod excavator;
mod excavator_coupling;
mod faults;
mod hydraulic_mode;
mod physics;
mod registry_and_ports;
mod robustness;
mod soil;
mod steady_velocity;
mod valve_response;
