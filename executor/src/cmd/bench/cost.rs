//! `phalanx bench cost`.

#[derive(clap::Args, Debug, Default)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`phalanx bench cost` is not built yet")
}
