//! Integration tests of can_matrix: one binary, one module per area, shared helpers.

mod binding;
mod bus_load;
mod dbc;
mod e2e;
mod interaction;
mod props;
mod protocol;
mod protocol_pins;
