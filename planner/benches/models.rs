//! Criterion benches of the motion models (filled in with the learner).
fn main() {}
