//! `mmvae report RESULTS -o PAGE`: the results page from a folder of cell summaries.

use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ReportArgs {
    /// Folder of cell summaries (`*.json`), e.g. `results`.
    pub results: PathBuf,
    /// The page to write, e.g. `docs/results.md`.
    #[arg(short, long)]
    pub output: PathBuf,
}

pub fn run(a: &ReportArgs) -> anyhow::Result<()> {
    mmvae_lab::report::write_page(&a.results, &a.output)
}
