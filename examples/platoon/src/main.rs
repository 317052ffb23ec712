//! `platoon`: every `phalanx` command, for the platoon model.

fn main() {
    executor::main_with(&[executor::model::<platoon::Platoon>()]);
}
