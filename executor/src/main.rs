//! `phalanx`: the command line of the Phalanx real-time executor, with the built-in
//! models (seed 001's unicycle, seed 000's double integrator); everything else is in the
//! `executor` library.

fn main() {
    executor::main_with(&executor::builtin_models());
}
