//! Generates the surrogate.v1 code without a system `protoc`: protox parses
//! the files, tonic-prost-build generates from the descriptor set, and the
//! encoded set is kept in OUT_DIR for gRPC reflection.

use std::path::PathBuf;

use prost_types::FileDescriptorSet;

/// Paths relative to this crate (the include root is `.`).
const PROTOS: &[&str] = &[
    "surrogate/v1/affordance.proto",
    "surrogate/v1/frames.proto",
    "surrogate/v1/perception_service.proto",
    "surrogate/v1/planner.proto",
    "surrogate/v1/sensor.proto",
    "surrogate/v1/session.proto",
    "surrogate/v1/simulator.proto",
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // Printed by hand as well: cheap, and emit_rerun_if_changed has had gaps
    // (grpc-rust#2415, #2511).
    for p in PROTOS {
        println!("cargo:rerun-if-changed={p}");
    }
    println!("cargo:rerun-if-changed=build.rs");

    let fds: FileDescriptorSet = protox::compile(PROTOS, ["."])?;

    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(out_dir.join("surrogate_descriptor.bin"), prost::Message::encode_to_vec(&fds))?;

    tonic_prost_build::configure()
        // Cloud and image payloads become `bytes::Bytes`: clones are free.
        .bytes(".surrogate")
        .emit_rerun_if_changed(false)
        .compile_fds(fds)?;
    Ok(())
}
