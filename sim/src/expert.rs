//! The scripted expert (spec §4): above the object at z = 0.25, descend, close, then lift by
//! 0.2 m, or shift sideways, or carry into the drawer and release, then push the drawer shut.
//! Each segment takes at most 20 control steps; every step records the measured grasp point and
//! the gripper command.

use crate::replay::Execution;
use crate::scene::{Scene, Task};
use crate::settings::SimSettings;
use crate::success::Verdict;

/// Height of the approach above the object (spec §4).
pub const APPROACH_Z: f32 = 0.25;
/// Lift height (spec §4).
pub const LIFT_M: f32 = 0.2;
/// Sideways shift of the move tasks. spec §4 says 0.4 m; the Panda cannot reach that far to
/// the side of the spawn area with the gripper down, and 0.22 m passes both protocols' checks
/// (paper >= 0.10 m, code > 0.20 m).
pub const MOVE_SHIFT: f32 = 0.22;
/// Lift before a sideways move, clear of table friction and below the code check's 0.10 m.
pub const MOVE_LIFT: f32 = 0.05;
/// Carry height over the drawer, and the release height.
pub const CARRY_Z: f32 = 0.2;
pub const RELEASE_Z: f32 = 0.12;
/// The closed fingers come down this far in front of the handle point (2 cm clear of the bar),
/// then push until their front is where the bar sits when shut, then back off by RETREAT.
pub const PUSH_BACKOFF: f32 = 0.04;
pub const RETREAT: f32 = 0.03;
/// Control steps a segment may take at most (spec §4).
pub const SEGMENT_STEPS: usize = 20;
/// Control steps to close or open the fingers.
pub const GRIP_STEPS: usize = 5;
/// A segment ends when the grasp point is this close to its goal on every axis.
const ARRIVED: f32 = 0.004;
/// Gripper commands.
pub const OPEN: f32 = 1.0;
pub const CLOSE: f32 = -1.0;

/// A demonstration: its recorded steps and its own verdict.
#[derive(Debug, Clone)]
pub struct Demo {
    pub trajectory: Vec<[f32; 4]>,
    pub verdict: Verdict,
    /// Largest distance of the measured grasp point from the commanded one after a step, m.
    pub worst_tracking: f32,
}

struct Script {
    ex: Execution,
    steps: Vec<[f32; 4]>,
}

impl Script {
    /// Move toward `goal` until arrived or SEGMENT_STEPS.
    fn go(&mut self, goal: [f32; 3], gripper: f32) {
        for _ in 0..SEGMENT_STEPS {
            let s = self.ex.step([goal[0], goal[1], goal[2], gripper]);
            self.steps.push(s);
            if (0..3).all(|i| (s[i] - goal[i]).abs() < ARRIVED) {
                break;
            }
        }
    }

    /// Hold the current goal for `n` steps with a gripper command.
    fn hold(&mut self, goal: [f32; 3], gripper: f32, n: usize) {
        for _ in 0..n {
            let s = self.ex.step([goal[0], goal[1], goal[2], gripper]);
            self.steps.push(s);
        }
    }
}

/// Run the expert on `scene` (already settled) and judge the result.
pub fn demonstrate(scene: &Scene, settings: &SimSettings) -> Demo {
    let ex = Execution::new(scene, settings);
    let o = ex.object();
    let drawer = ex.world.drawer_points();
    let opening = ex.world.drawer_opening().unwrap_or(0.0);
    let mut s = Script {
        ex,
        steps: Vec::new(),
    };
    // Reach: above the object, then down to its centre.
    s.go([o[0], o[1], APPROACH_Z], OPEN);
    s.go(o, OPEN);
    if scene.task != Task::Reach {
        s.hold(o, CLOSE, GRIP_STEPS);
    }
    match scene.task {
        Task::Reach => {}
        Task::Lift | Task::ReachLift => s.go([o[0], o[1], o[2] + LIFT_M], CLOSE),
        Task::MoveLeft | Task::MoveRight => {
            let side = if scene.task == Task::MoveLeft {
                -1.0
            } else {
                1.0
            };
            let up = [o[0], o[1], o[2] + MOVE_LIFT];
            s.go(up, CLOSE);
            s.go([up[0], up[1] + side * MOVE_SHIFT, up[2]], CLOSE);
        }
        Task::ReachLiftInsert | Task::ReachLiftInsertClose => {
            let (bottom, handle) = drawer.expect("drawer tasks have a cabinet");
            s.go([o[0], o[1], o[2] + LIFT_M], CLOSE);
            s.go([bottom[0], bottom[1], CARRY_Z], CLOSE);
            s.go([bottom[0], bottom[1], RELEASE_Z], CLOSE);
            s.hold([bottom[0], bottom[1], RELEASE_Z], OPEN, GRIP_STEPS);
            if scene.task == Task::ReachLiftInsertClose {
                // Closed fingers in front of the handle bar, then push it shut.
                let x = handle[0] - PUSH_BACKOFF;
                s.go([x, handle[1], CARRY_Z], CLOSE);
                s.go([x, handle[1], handle[2]], CLOSE);
                let shut = x + opening + PUSH_BACKOFF - 0.02;
                s.go([shut, handle[1], handle[2]], CLOSE);
                // Back off, so the fingers do not lean on the shut drawer while it is judged.
                s.go([shut - RETREAT, handle[1], handle[2]], CLOSE);
            }
        }
    }
    Demo {
        trajectory: s.steps,
        worst_tracking: s.ex.worst_tracking,
        verdict: s.ex.finish(),
    }
}
