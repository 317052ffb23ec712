//! `phalanx bench wakeup`.

#[derive(clap::Args, Debug, Default)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`phalanx bench wakeup` is not built yet")
}
