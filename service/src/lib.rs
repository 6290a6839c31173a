//! Surrogate's gRPC service: `surrogate.v1.PerceptionService` over the
//! compute engine ([`perception`]), frames in and out ([`frames`],
//! [`frame_api`], fed by [`sources`]: simulator, replay, robot push), the
//! simulated busy box's controls ([`simulator_api`]), the shared world model
//! ([`session_api`]), recordings
//! ([`recording`]), the status-code table ([`error`]) and server composition
//! with health and reflection ([`server`]).

pub mod affordance;
pub mod error;
pub mod frame_api;
pub mod frames;
pub mod perception;
pub mod recording;
pub mod server;
pub mod session_api;
pub mod session_robot;
pub mod simulator_api;
pub mod sources;

pub use error::ServiceError;
pub use perception::PerceptionApi;
pub use server::{ServerConfig, run, serve_with_listener};
