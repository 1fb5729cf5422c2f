//! Test code shared by the integration tests.
#![allow(dead_code)]

pub mod camera;
pub mod camera_conformance;
pub mod conformance;
pub mod perception;
