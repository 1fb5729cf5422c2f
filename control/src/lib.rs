//! Robot model, kinematics, interpolation and the control loop.
