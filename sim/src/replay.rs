//! Executing trajectories in a rebuilt scene: the recorder shared by the expert and by replay of
//! any trajectory (dataset, model, file), ending in both protocols' verdicts.

use crate::scene::{Scene, Task};
use crate::settings::SimSettings;
use crate::success::{judge, Rollout, Verdict};
use crate::world::{World, WorldOptions};

/// Idle control steps before judging the drawer tasks (spec §6: "after 15 idle steps").
pub const DRAWER_IDLE_STEPS: usize = 15;

/// A world being driven step by step, recording what the success checks need.
pub struct Execution {
    pub world: World,
    pub task: Task,
    target: usize,
    last_gripper: f32,
    rollout: Rollout,
    /// Largest distance of the measured grasp point from the commanded one after a step, m.
    pub worst_tracking: f32,
}

impl Execution {
    /// Build `scene`'s world and record its starting state.
    pub fn new(scene: &Scene, settings: &SimSettings) -> Self {
        let world = World::new(scene, settings, &WorldOptions::default());
        let target = scene.target;
        let o = world.object_pose(target);
        let rollout = Rollout {
            object: vec![[o[0], o[1], o[2]]],
            handle: world.drawer_points().map(|(_, h)| (h, h)),
            ..Rollout::default()
        };
        Self {
            world,
            task: scene.task,
            target,
            last_gripper: 1.0,
            rollout,
            worst_tracking: 0.0,
        }
    }

    /// Target object centre now.
    pub fn object(&self) -> [f32; 3] {
        let o = self.world.object_pose(self.target);
        [o[0], o[1], o[2]]
    }

    /// One control step toward `cmd` (x, y, z, gripper); returns the recorded step: the measured
    /// grasp point and the gripper command.
    pub fn step(&mut self, cmd: [f32; 4]) -> [f32; 4] {
        let e = self.world.control_step(cmd);
        self.worst_tracking = self.worst_tracking.max(self.world.tracking_error());
        self.last_gripper = cmd[3];
        self.rollout.ee.push(e);
        let o = self.object();
        self.rollout.object.push(o);
        [e[0], e[1], e[2], cmd[3]]
    }

    /// Idle where the task needs it, then judge.
    pub fn finish(mut self) -> Verdict {
        if matches!(
            self.task,
            Task::ReachLiftInsert | Task::ReachLiftInsertClose
        ) {
            self.world.idle(DRAWER_IDLE_STEPS, self.last_gripper);
        }
        self.rollout.object_end = self.object();
        if let Some((bottom, handle)) = self.world.drawer_points() {
            self.rollout.drawer_bottom = Some(bottom);
            if let Some(h) = self.rollout.handle.as_mut() {
                h.1 = handle;
            }
            self.rollout.drawer_opening = self.world.drawer_opening();
        }
        self.rollout.object_in_drawer = self.world.in_drawer(self.rollout.object_end);
        judge(self.task, &self.rollout, self.world.settings.grasp_assist)
    }
}

/// Execute the first `steps` steps of `trajectory` (absolute grasp-point targets and gripper
/// commands) in `scene`'s world, and judge it. `steps` beyond the trajectory's length hold its
/// last step.
pub fn replay(scene: &Scene, trajectory: &[[f32; 4]], steps: usize) -> Verdict {
    replay_with(scene, trajectory, steps, &SimSettings::default())
}

/// [`replay`] under explicit settings (those stored with a dataset, another arm drive, ...).
pub fn replay_with(
    scene: &Scene,
    trajectory: &[[f32; 4]],
    steps: usize,
    settings: &SimSettings,
) -> Verdict {
    let mut ex = Execution::new(scene, settings);
    if let Some(&last) = trajectory.last() {
        for i in 0..steps {
            ex.step(*trajectory.get(i).unwrap_or(&last));
        }
    }
    ex.finish()
}
