//! The gRPC contract of cl4ad (package `cl4ad.v1`), generated once here and
//! re-exported as [`pb`]. `proto/cl4ad/v1/curriculum.proto` is the documentation
//! of every rpc and field.

/// Generated messages, the `Curriculum` service trait and its client.
pub mod pb {
    tonic::include_proto!("cl4ad.v1");
}

/// Encoded `FileDescriptorSet` of the contract, for gRPC reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/cl4ad_descriptor.bin"));
