//! An executed episode as the camera saw it: a trajectory run in a scene's world step by step
//! as [`crate::replay::replay_with`] runs it, recording the measured grasp-point path and a
//! camera frame every few steps, ending in the same verdict.

use image::RgbImage;

use crate::camera::{render_raw, Camera};
use crate::replay::Execution;
use crate::scene::Scene;
use crate::settings::SimSettings;
use crate::success::Verdict;
use crate::world::{World, WorldOptions};

/// How an episode is filmed.
#[derive(Debug, Clone, Copy)]
pub struct Filming {
    /// Frame side, pixels (rendered at this size, not resized).
    pub size: usize,
    /// A frame after every `every`-th control step (and after the last).
    pub every: usize,
}

impl Default for Filming {
    /// 128 px every 2 steps: 12.5 frames per second of the 25 Hz control.
    fn default() -> Self {
        Self {
            size: 128,
            every: 2,
        }
    }
}

/// What an executed trajectory did.
#[derive(Debug, Clone)]
pub struct Episode {
    pub verdict: Verdict,
    /// Measured grasp point (world frame, m) before the first step, then after every step.
    pub path: Vec<[f32; 3]>,
    /// Camera frames, `size` x `size` RGB: the start, then every `every` steps and the end.
    pub frames: Vec<RgbImage>,
}

/// Execute the first `steps` steps of `trajectory` in `scene` (as `replay_with`: steps beyond
/// its length hold its last step), filming it.
pub fn film(
    scene: &Scene,
    trajectory: &[[f32; 4]],
    steps: usize,
    settings: &SimSettings,
    filming: &Filming,
) -> Episode {
    let camera = Camera::default();
    // The start frame comes from a world of its own: refreshing the executing world's
    // collision view before its first step would change the contacts it starts from.
    let mut still = World::new(scene, settings, &WorldOptions::default());
    still.update_queries();
    let mut frames = vec![render_raw(&still, &camera, filming.size)];
    let mut path = vec![still.ee()];
    let mut ex = Execution::new(scene, settings);
    if let Some(&last) = trajectory.last() {
        for i in 0..steps {
            let s = ex.step(*trajectory.get(i).unwrap_or(&last));
            path.push([s[0], s[1], s[2]]);
            if (i + 1) % filming.every.max(1) == 0 || i + 1 == steps {
                frames.push(render_raw(&ex.world, &camera, filming.size));
            }
        }
    }
    Episode {
        verdict: ex.finish(),
        path,
        frames,
    }
}
