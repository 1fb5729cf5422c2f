//! The rapier simulator backend.
