//! Surrogate's gRPC API, package `surrogate.v1`: the code generated from
//! `proto/surrogate/v1/*.proto`, the encoded descriptor set for reflection,
//! [`convert`], which validates wire messages at the edge and turns them into the
//! compute engine's types (and back), and plain `From` conversions of geometry to and from
//! nalgebra ([`geometry`]).

pub mod convert;
pub mod geometry;

/// Generated code, laid out like the proto packages.
pub mod surrogate {
    pub mod v1 {
        #![allow(missing_debug_implementations, reason = "generated code")]
        #![allow(clippy::all, clippy::allow_attributes_without_reason, reason = "generated code")]
        tonic::include_proto!("surrogate.v1");
    }
}

pub use surrogate::v1;

/// The encoded `FileDescriptorSet` of every surrogate.v1 file and its
/// imports, for `tonic-reflection`.
pub const FILE_DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/surrogate_descriptor.bin"));

/// Full name of the perception service, as health checks and reflection use it.
pub const PERCEPTION_SERVICE_NAME: &str = "surrogate.v1.PerceptionService";

/// Full name of the frame service.
pub const FRAME_SERVICE_NAME: &str = "surrogate.v1.FrameService";

/// Full name of the session (world model) service.
pub const SESSION_SERVICE_NAME: &str = "surrogate.v1.SessionService";

/// Full name of the simulator service.
pub const SIMULATOR_SERVICE_NAME: &str = "surrogate.v1.SimulatorService";

/// Full name of the planner service.
pub const PLANNER_SERVICE_NAME: &str = "surrogate.v1.PlannerService";

/// gRPC reflection over this API and the health service, as both our servers offer it
/// (`build_v1()` and `build_v1alpha()` give the two protocol versions clients use).
pub fn reflection_builder() -> tonic_reflection::server::Builder<'static> {
    tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
}
