//! `mmvae replay`: execute a trajectory from a CSV file (written by a C/C++ program, say) in the
//! Rapier simulation of a scene written by `mmvae scene`, and print both protocols' verdicts.

use std::path::PathBuf;

use mmvae_sim::replay::replay_with;
use mmvae_sim::scene_files::{read_scene_file, read_trajectory_csv};
use mmvae_sim::settings::{ArmDrive, SimSettings};
use mmvae_sim::success::DEFAULT_STEPS;

#[derive(clap::Args)]
pub struct ReplayArgs {
    /// scene.json written by `mmvae scene`.
    #[arg(long)]
    pub scene: PathBuf,
    /// Trajectory CSV: a header `x,y,z,gripper`, then one 25 Hz step per line.
    #[arg(long)]
    pub trajectory: PathBuf,
    /// Steps executed (the trajectory's last step is held past its end).
    #[arg(long, default_value_t = DEFAULT_STEPS)]
    pub steps: usize,
    /// `motors` (the multibody on joint motors) or `kinematic` (an ideal joint servo).
    #[arg(long, default_value_t = SimSettings::default().arm)]
    pub arm: ArmDrive,
    /// Print the verdict as JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: &ReplayArgs) -> anyhow::Result<()> {
    let file = read_scene_file(&a.scene)?;
    let trajectory = read_trajectory_csv(&a.trajectory)?;
    let settings = SimSettings {
        arm: a.arm,
        ..SimSettings::default()
    };
    let v = replay_with(&file.scene, &trajectory, a.steps, &settings);
    if a.json {
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let word = |ok: bool| if ok { "success" } else { "failure" };
    let cm = |m: f32| format!("{:.1} cm", 100.0 * m);
    println!(
        "{} seed {} scene {}: \"{}\"; {} steps of {} executed by the {} arm",
        file.preset,
        file.seed,
        file.index,
        file.instruction,
        a.steps,
        trajectory.len(),
        a.arm
    );
    println!("paper's text:  {}", word(v.paper));
    println!("authors' code: {}", word(v.code));
    let d = &v.distances;
    println!(
        "closest approach {} (L1 {}), object lifted {} (most {}), moved sideways {}",
        cm(d.reach_euclidean),
        cm(d.reach_l1),
        cm(d.lift_final),
        cm(d.lift_max),
        cm(d.lateral)
    );
    Ok(())
}
