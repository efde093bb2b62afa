//! The generated gRPC types and services of `proto/layup/v1/planner.proto` (package `layup.v1`).

#![allow(clippy::all, clippy::pedantic, missing_docs)]

tonic::include_proto!("layup.v1");

/// The encoded descriptor set of the layup protos, served by the reflection service.
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/layup_descriptor.bin"));
