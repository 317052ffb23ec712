//! `phalanx bench ipc`.

#[derive(clap::Args, Debug, Default)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`phalanx bench ipc` is not built yet")
}
