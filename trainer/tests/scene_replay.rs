//! `mmvae scene` and `mmvae replay` from the command line, as the README's C section runs them:
//! the expert's trajectory of the written scene replays to success, staying put to failure, and
//! a broken trajectory file is refused with its line.

use std::path::Path;
use std::process::Command;

use mmvae_sim::expert::demonstrate;
use mmvae_sim::scene_files::{read_scene_file, trajectory_csv};
use mmvae_sim::settings::{ArmDrive, SimSettings};

fn mmvae(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_mmvae"))
        .args(args)
        .output()
        .unwrap()
}

/// `mmvae replay` of `csv` in the scene of `dir`, executing `steps` steps.
fn replay(dir: &Path, csv: &str, steps: usize) -> std::process::Output {
    let path = dir.join("traj.csv");
    std::fs::write(&path, csv).unwrap();
    let scene = dir.join("scene.json");
    mmvae(&[
        "replay",
        "--scene",
        scene.to_str().unwrap(),
        "--trajectory",
        path.to_str().unwrap(),
        "--arm",
        "kinematic",
        "--steps",
        &steps.to_string(),
        "--json",
    ])
}

#[test]
fn a_written_scene_replays_the_experts_trajectory_to_success() {
    let dir = tempfile::tempdir().unwrap();
    let out = mmvae(&[
        "scene",
        "--preset",
        "lift-1distractor",
        "--seed",
        "3",
        "-o",
        dir.path().to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{out:?}");
    let file = read_scene_file(&dir.path().join("scene.json")).unwrap();
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        file.instruction
    );
    assert!(
        file.instruction.starts_with("lift the "),
        "{}",
        file.instruction
    );

    let settings = SimSettings {
        arm: ArmDrive::Kinematic,
        ..SimSettings::default()
    };
    let demo = demonstrate(&file.scene, &settings);
    let verdict = |out: std::process::Output| {
        assert!(out.status.success(), "{out:?}");
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let steps = demo.trajectory.len();
    let done = verdict(replay(dir.path(), &trajectory_csv(&demo.trajectory), steps));
    assert_eq!(done["paper"], true, "{done}");
    assert_eq!(done["code"], true, "{done}");
    let idle = verdict(replay(
        dir.path(),
        &trajectory_csv(&demo.trajectory[..1]),
        steps,
    ));
    assert_eq!(idle["paper"], false, "{idle}");

    let broken = replay(dir.path(), "x,y,z,gripper\n0.1,0.2\n", steps);
    assert!(!broken.status.success());
    let err = String::from_utf8_lossy(&broken.stderr);
    assert!(err.contains("traj.csv line 2"), "{err}");
}
