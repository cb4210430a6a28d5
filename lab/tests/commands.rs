//! The `mmvae` commands end to end: `train` (and `--resume`), `export` and `infer` on a tiny
//! synthetic dataset; `scene` and `replay` as the README's C section runs them: the expert's
//! trajectory of the written scene replays to success, staying put to failure, and a broken
//! trajectory file is refused with its line; an unknown preset is refused by name.

use std::path::Path;
use std::process::Command;

use mmvae_sim::expert::demonstrate;
use mmvae_sim::scene_files::{read_scene_file, trajectory_csv};
use mmvae_sim::settings::{ArmDrive, SimSettings};
use mmvae_trainer::synthetic;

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

/// Every command that takes a preset refuses an unknown one before doing anything, naming it
/// and listing the presets.
#[test]
fn an_unknown_preset_on_the_command_line_is_named_with_the_presets() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    for args in [
        &["scene", "--preset", "reach-moon", "-o", out][..],
        &[
            "data",
            "gen",
            "--preset",
            "reach-moon",
            "--n",
            "1",
            "--out",
            out,
        ],
        &["eval", "m.safetensors", "--preset", "reach-moon"],
        &[
            "catalog",
            "m.safetensors",
            "--recipe",
            "r.toml",
            "--presets",
            "reach-fixed,reach-moon",
        ],
    ] {
        let o = mmvae(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains("unknown preset `reach-moon`") && err.contains("reach-lift-insert-var2"),
            "{args:?}: {err}"
        );
    }
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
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

#[test]
fn cli_trains_exports_and_infers() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    std::fs::create_dir(&data).unwrap();
    synthetic::write_dataset(&data, &synthetic::samples(12, 16, 8), 16, 8).unwrap();
    // A second folder: the run trains on both as one set (one model for several presets).
    let data2 = dir.path().join("data2");
    std::fs::create_dir(&data2).unwrap();
    synthetic::write_dataset(&data2, &synthetic::samples(6, 16, 8), 16, 8).unwrap();
    let config = dir.path().join("tiny.toml");
    std::fs::write(
        &config,
        synthetic::tiny_toml("mopoe", true, "spatial_softmax", "")
            .replace("epochs = 2", "epochs = 1"),
    )
    .unwrap();
    let run_dir = dir.path().join("run");
    let exe = env!("CARGO_BIN_EXE_mmvae");
    let ok = |args: &[&std::ffi::OsStr]| {
        let out = Command::new(exe).args(args).output().unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let train: [&std::ffi::OsStr; 9] = [
        "train".as_ref(),
        "--config".as_ref(),
        config.as_os_str(),
        "--data".as_ref(),
        data.as_os_str(),
        "--data".as_ref(),
        data2.as_os_str(),
        "--out".as_ref(),
        run_dir.as_os_str(),
    ];
    let out = Command::new(exe).args(train).output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    let counts = log
        .split_once(" training / ")
        .map(|(a, b)| (a.rsplit(' ').next().unwrap(), b.split(' ').next().unwrap()));
    let (train_n, val_n) = counts.unwrap_or_else(|| panic!("no sample counts in {log}"));
    assert_eq!(
        train_n.parse::<usize>().unwrap() + val_n.parse::<usize>().unwrap(),
        18,
        "{log}"
    );
    // The training curve is drawn after every epoch.
    let png = std::fs::read(run_dir.join(mmvae_lab::pipeline::LOSS_PNG)).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    ok(&[&train[..], &["--resume".as_ref()]].concat());
    let model = dir.path().join("model.safetensors");
    ok(&[
        "export".as_ref(),
        run_dir.as_os_str(),
        "-o".as_ref(),
        model.as_os_str(),
    ]);
    let out = ok(&[
        "infer".as_ref(),
        "--model".as_ref(),
        model.as_os_str(),
        "--data".as_ref(),
        data.as_os_str(),
        "--count".as_ref(),
        "4".as_ref(),
    ]);
    assert!(
        out.contains("mean x,y,z error") && out.contains("/4 exact"),
        "{out}"
    );
    // A config that does not fit the dataset is refused with the field named.
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        std::fs::read_to_string(&config)
            .unwrap()
            .replace("heads = 2", "heads = 3"),
    )
    .unwrap();
    let out = Command::new(exe)
        .args([
            "train".as_ref(),
            "--config".as_ref(),
            bad.as_os_str(),
            "--data".as_ref(),
            data.as_os_str(),
            "--out".as_ref(),
            dir.path().join("r2").as_os_str(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("heads"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
