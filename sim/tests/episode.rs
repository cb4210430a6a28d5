//! A filmed episode is the replayed one: the same verdict as `replay_with`, a grasp-point path
//! of one point per step, and frames that show the arm moving.

use mmvae_sim::episode::{film, Filming};
use mmvae_sim::expert::demonstrate;
use mmvae_sim::presets::Preset;
use mmvae_sim::replay::replay_with;
use mmvae_sim::settings::{ArmDrive, SimSettings};

#[test]
fn a_filmed_episode_matches_its_replay() {
    let settings = SimSettings {
        arm: ArmDrive::Kinematic,
        ..SimSettings::default()
    };
    let scene = mmvae_sim::test_scene(&Preset::from_name("lift-random").unwrap(), 5, 0);
    let traj = demonstrate(&scene, &settings).trajectory;
    let steps = traj.len().min(30);
    let filming = Filming { size: 48, every: 4 };
    let ep = film(&scene, &traj, steps, &settings, &filming);
    assert_eq!(ep.verdict, replay_with(&scene, &traj, steps, &settings));
    assert_eq!(ep.path.len(), steps + 1);
    // The start, every 4th step, and the last when it is not one of them.
    assert_eq!(ep.frames.len(), 1 + steps.div_ceil(4));
    assert!(ep.frames.iter().all(|f| f.dimensions() == (48, 48)));
    assert_ne!(ep.frames.first(), ep.frames.last());
    // The grasp point went somewhere: the start is the neutral pose, the end is not.
    let (a, b) = (ep.path[0], ep.path[steps]);
    assert!(
        (0..3).map(|k| (a[k] - b[k]).abs()).sum::<f32>() > 0.01,
        "{a:?} {b:?}"
    );
}

#[test]
fn an_empty_trajectory_films_only_the_start() {
    let scene = mmvae_sim::test_scene(&Preset::from_name("reach-fixed").unwrap(), 1, 0);
    let ep = film(
        &scene,
        &[],
        10,
        &SimSettings::default(),
        &Filming::default(),
    );
    assert_eq!((ep.path.len(), ep.frames.len()), (1, 1));
}
