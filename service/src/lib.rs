//! Surrogate's perception gRPC service: `surrogate.v1.PerceptionService`
//! over the compute engine ([`perception`]), the status-code table
//! ([`error`]) and server composition with health and reflection
//! ([`server`]).

pub mod error;
pub mod perception;
pub mod server;

pub use error::ServiceError;
pub use perception::PerceptionApi;
pub use server::{ServerConfig, run, serve_with_listener};
