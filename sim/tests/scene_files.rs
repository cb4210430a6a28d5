//! A scene folder holds the test scene's own image and description, and a trajectory read back
//! from CSV replays to the same verdict as the trajectory itself.

use mmvae_sim::expert::demonstrate;
use mmvae_sim::presets::Preset;
use mmvae_sim::replay::replay;
use mmvae_sim::scene_files::{
    read_scene_file, read_trajectory_csv, trajectory_csv, write_scene_dir, SceneFilesError,
};
use mmvae_sim::settings::SimSettings;

#[test]
fn scene_folder_holds_the_test_scenes_image_instruction_and_description() {
    let dir = tempfile::tempdir().unwrap();
    let preset = Preset::from_name("reach-1distractor").unwrap();
    let written = write_scene_dir(&preset, 5, 3, dir.path()).unwrap();
    let scene = mmvae_sim::test_scene(&preset, 5, 3);
    assert_eq!(written.scene, scene);

    let ppm = std::fs::read(dir.path().join("scene.ppm")).unwrap();
    let header = b"P6\n64 64\n255\n";
    assert_eq!(&ppm[..header.len()], header);
    assert_eq!(ppm[header.len()..], mmvae_sim::render(&scene)[..]);
    let png = image::open(dir.path().join("scene.png")).unwrap().to_rgb8();
    assert_eq!(png.into_raw(), ppm[header.len()..]);

    let target = scene.objects[scene.target].kind.word();
    let instruction = std::fs::read_to_string(dir.path().join("instruction.txt")).unwrap();
    assert_eq!(instruction, format!("reach the {target}\n"));

    let read = read_scene_file(&dir.path().join("scene.json")).unwrap();
    assert_eq!(read, written);
}

#[test]
fn a_misspelt_key_in_a_scene_file_names_it() {
    let dir = tempfile::tempdir().unwrap();
    let preset = Preset::from_name("reach-random").unwrap();
    write_scene_dir(&preset, 1, 0, dir.path()).unwrap();
    let path = dir.path().join("scene.json");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("\"index\"", "\"idx\"");
    std::fs::write(&path, text).unwrap();
    let err = read_scene_file(&path).unwrap_err().to_string();
    assert!(err.contains("idx") && err.contains("scene.json"), "{err}");
}

#[test]
fn the_experts_trajectory_through_csv_succeeds_and_staying_put_fails() {
    let preset = Preset::from_name("reach-random").unwrap();
    let scene = mmvae_sim::test_scene(&preset, 2, 0);
    let demo = demonstrate(&scene, &SimSettings::default());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("traj.csv");
    std::fs::write(&path, trajectory_csv(&demo.trajectory)).unwrap();
    let read = read_trajectory_csv(&path).unwrap();
    assert_eq!(read, demo.trajectory);
    let steps = read.len();
    let verdict = replay(&scene, &read, steps);
    assert!(verdict.paper && verdict.code, "{verdict:?}");

    let start = [read[0]];
    let idle = replay(&scene, &start, steps);
    assert!(!idle.paper && !idle.code, "{idle:?}");
}

#[test]
fn a_bad_trajectory_csv_names_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("traj.csv");
    let check = |text: &str, needle: &str, line: usize| {
        std::fs::write(&path, text).unwrap();
        match read_trajectory_csv(&path) {
            Err(SceneFilesError::Csv {
                line: l, reason, ..
            }) => {
                assert_eq!(l, line, "{reason}");
                assert!(reason.contains(needle), "{reason}");
            }
            other => panic!("{text:?}: {other:?}"),
        }
    };
    check("x,y,z,gripper\n0.5,0,0.1,1\n0.5,0,0.1\n", "3 values", 3);
    check("0.5,0,0.1,1\n0.5,NaN,0.1,1\n", "`NaN`", 2);
    check("0.5,0,zero,1\n", "`zero`", 1);
    std::fs::write(&path, "x,y,z,gripper\n\n").unwrap();
    assert!(matches!(
        read_trajectory_csv(&path),
        Err(SceneFilesError::EmptyTrajectory { .. })
    ));
}
