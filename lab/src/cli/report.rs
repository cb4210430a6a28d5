//! `mmvae report RESULTS [--catalog CATALOG] -o PAGE`: the results page from a folder of cell
//! summaries and the catalog of shipped models.

use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ReportArgs {
    /// Folder of cell summaries (`*.json`), e.g. `results`.
    pub results: PathBuf,
    /// The catalog of shipped models whose figures open the page, e.g. `models/models.json`.
    #[arg(long)]
    pub catalog: Option<PathBuf>,
    /// The page to write, e.g. `docs/results.md`.
    #[arg(short, long)]
    pub output: PathBuf,
}

pub fn run(a: &ReportArgs) -> anyhow::Result<()> {
    mmvae_lab::report::write_page(&a.results, a.catalog.as_deref(), &a.output)
}
