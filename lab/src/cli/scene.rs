//! `mmvae scene`: one unseen test scene as files for a C/C++ program (image, instruction,
//! description), the start of the loop that `mmvae replay` closes.

use std::path::PathBuf;

use mmvae_sim::presets::Preset;
use mmvae_sim::scene_files::write_scene_dir;

#[derive(clap::Args)]
pub struct SceneArgs {
    /// One of the 36 preset names, e.g. `reach-1distractor`.
    #[arg(long)]
    pub preset: Preset,
    /// Seed of the test scene stream (separate from every training stream).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Index of the scene in that stream.
    #[arg(long, default_value_t = 0)]
    pub index: usize,
    /// Folder for scene.ppm, scene.png, instruction.txt and scene.json.
    #[arg(short, long)]
    pub out: PathBuf,
}

pub fn run(a: &SceneArgs) -> anyhow::Result<()> {
    let file = write_scene_dir(&a.preset, a.seed, a.index, &a.out)?;
    println!("{}", file.instruction);
    eprintln!(
        "wrote {}: scene.ppm, scene.png, instruction.txt, scene.json",
        a.out.display()
    );
    Ok(())
}
