//! The service's wire types at the gRPC edge: every encode and decode between the domain types
//! inside the process and the `surrogate.v1` messages, one file per service.

pub mod frames;
pub mod perception;
pub mod planner;
pub mod session;
