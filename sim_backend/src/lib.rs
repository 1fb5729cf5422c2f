//! The rapier simulator backend.
pub mod scenario;
