//! `platoon`: every `phalanx` command, for the platoon model.

fn main() {
    executor::main_with(&[executor::generic_model::<platoon::Platoon>()]);
}
