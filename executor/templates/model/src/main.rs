//! Every `phalanx` command, for this model: `simulate`, `run`, `schedule`, `report`, `bench`.

fn main() {
    executor::main_with(&[executor::model::<{{crate_name}}::Consensus>()]);
}
