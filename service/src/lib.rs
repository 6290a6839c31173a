//! Surrogate's gRPC service. Its parts:
//!
//! - [`frames`]: the frame store every source feeds and every view reads, fed by [`sources`]
//!   (simulator, replay, robot push) and served by [`frame_api`];
//! - [`perception`]: `PerceptionService` over the compute engine, and the work on the
//!   supervisors' selections (segments, joint models, tracking, the grasp region) in domain types;
//! - [`session`]: `SessionService`, the shared world model's driver, which carries the
//!   supervisor's commands out on perception and on the planner service;
//! - [`simulator_api`]: the simulated busy box's controls;
//! - [`wire`]: every conversion between the service's domain types and wire types;
//! - [`error`]: the one table of gRPC status codes; [`server`]: composition with health and
//!   reflection.

pub mod error;
pub mod frame_api;
pub mod frames;
pub mod perception;
pub mod server;
pub mod session;
pub mod simulator_api;
pub mod sources;
pub mod wire;

pub use error::ServiceError;
pub use perception::PerceptionApi;
pub use server::{ServerConfig, run, serve_with_listener};
