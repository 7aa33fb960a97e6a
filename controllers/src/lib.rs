//! The paper's controllers (in progress).
