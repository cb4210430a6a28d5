//! Success checks of spec §6 for both protocols, the paper's text and the authors' code, with the
//! distances behind each verdict.

use serde::{Deserialize, Serialize};

use crate::scene::Task;

/// Steps executed per generated trajectory: the authors decode 100 and execute the first 70.
pub const DEFAULT_STEPS: usize = 70;

/// Reach-distance thresholds of the accuracy curve (paper Fig. 4), metres.
pub const CURVE_THRESHOLDS: [f32; 11] = [
    0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.08, 0.10, 0.12, 0.15, 0.20,
];

/// What a check needs from an executed trajectory.
#[derive(Debug, Clone, Default)]
pub struct Rollout {
    /// Measured grasp point after each control step.
    pub ee: Vec<[f32; 3]>,
    /// Target object centre before the first step, then after each step.
    pub object: Vec<[f32; 3]>,
    /// Target object centre at the end, after the idle steps.
    pub object_end: [f32; 3],
    /// Handle point before the first step and at the end (scenes with a drawer).
    pub handle: Option<([f32; 3], [f32; 3])>,
    /// Drawer-bottom point at the end.
    pub drawer_bottom: Option<[f32; 3]>,
    /// Whether the object ended inside the drawer's walls.
    pub object_in_drawer: bool,
    /// Drawer opening at the end, metres.
    pub drawer_opening: Option<f32>,
}

/// The measured quantities behind the verdicts (metres).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Distances {
    /// Closest Euclidean distance of the grasp point to the object's initial centre.
    pub reach_euclidean: f32,
    /// Closest L1 distance of the grasp point to the object's initial centre.
    pub reach_l1: f32,
    /// Object rise at the end, and the largest rise along the way.
    pub lift_final: f32,
    pub lift_max: f32,
    /// Object displacement along y at the end (left is -y).
    pub lateral: f32,
    /// L1 distance of the object to the drawer-bottom point at the end.
    pub insert_l1: Option<f32>,
    /// How far the handle moved toward the cabinet.
    pub handle_moved: Option<f32>,
    /// Drawer opening at the end.
    pub drawer_opening: Option<f32>,
}

/// Both protocols' verdicts and their distances.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    /// The paper's text.
    pub paper: bool,
    /// The authors' evaluation code.
    pub code: bool,
    pub distances: Distances,
    /// Whether a grasp assist was on (never, unless `SimSettings::grasp_assist`).
    pub grasp_assist: bool,
}

/// Which protocol a caller asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    Paper,
    Code,
}

impl Verdict {
    pub fn success(&self, p: Protocol) -> bool {
        match p {
            Protocol::Paper => self.paper,
            Protocol::Code => self.code,
        }
    }
}

/// Thresholds of spec §6.
const REACH: f32 = 0.06;
const PAPER_LIFT: f32 = 0.10;
const CODE_LIFT: f32 = 0.07;
const PAPER_MOVE: f32 = 0.10;
const CODE_MOVE: f32 = 0.20;
const CODE_MOVE_MAX_RISE: f32 = 0.10;
/// "Lifted" while moving, for the paper's move check: off the table by 2 cm at some point.
const PAPER_MOVE_RISE: f32 = 0.02;
const CODE_INSERT_L1: f32 = 0.19;
const CODE_HANDLE: f32 = 0.10;
/// "Drawer closed" for the paper's close check: within 2 cm of shut.
const PAPER_CLOSED: f32 = 0.02;

fn l1(a: [f32; 3], b: [f32; 3]) -> f32 {
    (0..3).map(|i| (a[i] - b[i]).abs()).sum()
}

fn l2(a: [f32; 3], b: [f32; 3]) -> f32 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f32>().sqrt()
}

/// The distances of a rollout.
pub fn distances(r: &Rollout) -> Distances {
    let start = r.object.first().copied().unwrap_or(r.object_end);
    let min =
        |f: &dyn Fn([f32; 3]) -> f32| r.ee.iter().map(|&e| f(e)).fold(f32::INFINITY, f32::min);
    Distances {
        reach_euclidean: min(&|e| l2(e, start)),
        reach_l1: min(&|e| l1(e, start)),
        lift_final: r.object_end[2] - start[2],
        lift_max: r
            .object
            .iter()
            .chain([&r.object_end])
            .map(|o| o[2] - start[2])
            .fold(f32::NEG_INFINITY, f32::max),
        lateral: r.object_end[1] - start[1],
        insert_l1: r.drawer_bottom.map(|b| l1(r.object_end, b)),
        handle_moved: r.handle.map(|(a, b)| b[0] - a[0]),
        drawer_opening: r.drawer_opening,
    }
}

/// Judge `task` on a rollout under both protocols.
pub fn judge(task: Task, r: &Rollout, grasp_assist: bool) -> Verdict {
    let d = distances(r);
    let reach = (d.reach_euclidean < REACH, d.reach_l1 < REACH);
    let lift_end = (d.lift_final >= PAPER_LIFT, d.lift_final > CODE_LIFT);
    let lift_any = (d.lift_max >= PAPER_LIFT, d.lift_max > CODE_LIFT);
    let moved = |sign: f32| {
        (
            sign * d.lateral >= PAPER_MOVE && d.lift_max >= PAPER_MOVE_RISE,
            sign * d.lateral > CODE_MOVE && d.lift_final.abs() < CODE_MOVE_MAX_RISE,
        )
    };
    let insert = (
        r.object_in_drawer,
        d.insert_l1.is_some_and(|v| v < CODE_INSERT_L1),
    );
    let close = (
        d.drawer_opening.is_some_and(|o| o < PAPER_CLOSED),
        d.handle_moved.is_some_and(|m| m > CODE_HANDLE),
    );
    let and = |a: (bool, bool), b: (bool, bool)| (a.0 && b.0, a.1 && b.1);
    let (paper, code) = match task {
        Task::Reach => reach,
        Task::Lift => lift_end,
        Task::MoveLeft => moved(-1.0),
        Task::MoveRight => moved(1.0),
        Task::ReachLift => and(reach, lift_end),
        Task::ReachLiftInsert => and(and(reach, lift_any), insert),
        Task::ReachLiftInsertClose => and(and(and(reach, lift_any), insert), close),
    };
    Verdict {
        paper,
        code,
        distances: d,
        grasp_assist,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rollout(ee: [f32; 3], end: [f32; 3]) -> Rollout {
        Rollout {
            ee: vec![ee],
            object: vec![[0.0, 0.0, 0.03]],
            object_end: end,
            ..Rollout::default()
        }
    }

    #[test]
    fn reach_protocols_differ_between_l2_and_l1() {
        // 4 cm off along two axes: 5.7 cm Euclidean (paper: yes) but 8 cm L1 (code: no).
        let v = judge(
            Task::Reach,
            &rollout([0.04, 0.04, 0.03], [0.0, 0.0, 0.03]),
            false,
        );
        assert!(v.paper && !v.code, "{v:?}");
    }

    #[test]
    fn a_9cm_lift_passes_the_code_but_not_the_paper() {
        let v = judge(Task::Lift, &rollout([0.0; 3], [0.0, 0.0, 0.12]), false);
        assert!(!v.paper && v.code, "{v:?}");
        assert!((v.distances.lift_final - 0.09).abs() < 1e-6);
    }

    #[test]
    fn moves_are_checked_toward_their_side() {
        let mut r = rollout([0.0; 3], [0.0, -0.22, 0.08]);
        r.object.push([0.0, -0.1, 0.08]);
        assert!(judge(Task::MoveLeft, &r, false).code);
        assert!(judge(Task::MoveLeft, &r, false).paper);
        assert!(!judge(Task::MoveRight, &r, false).code);
        assert!(!judge(Task::MoveRight, &r, false).paper);
    }
}
