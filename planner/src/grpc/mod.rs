//! `surrogate.v1.PlannerService` over gRPC: conversions at the edge, the status mapping, the
//! service and the server composition.

pub mod convert;
pub mod server;
pub mod service;
pub mod simulator;
pub mod status;
