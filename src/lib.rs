//! The slp application, in two layers. [`runtime`] is the stack: the rig builder, the push
//! compiler, the iceoryx2 services and nodes, record and replay. [`cli`] is the command line
//! over it: arguments, printing, exit codes, pictures. The CLI depends on the runtime, never the
//! reverse; the integration tests in `tests/` drive the same functions the binary runs.

pub mod cli;
pub mod runtime;
