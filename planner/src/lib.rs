//! Planning for slp: motion models of pushed boxes (Coulomb reference, viscous quasi-static), the
//! online learner of their parameters, push primitives, the RRT over the 3N configuration space and
//! the executor state machine (paper sections III and IV).
//!
//! Nothing is implemented yet: this crate is reserved by the architecture and is filled in by the
//! motion-model and planning issues. It is a pure library: no threads, no IPC, no simulator.
