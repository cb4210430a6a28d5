//! What a scene is, independent of the physics: task, objects and their poses, drawer, robot base.
//!
//! A `Scene` is everything closed-loop evaluation needs to rebuild a demonstration's world; it is
//! stored with every dataset sample (see `docs/dataset-format.md`).

use serde::{Deserialize, Serialize};

/// Most objects a scene holds (one target + two distractors).
pub const MAX_OBJECTS: usize = 3;

/// The graspable objects (spec §4). The discriminant is the id stored in datasets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[repr(u32)]
pub enum ObjectKind {
    Apple = 0,
    Lemon = 1,
    Soap = 2,
}

impl ObjectKind {
    pub const ALL: [ObjectKind; 3] = [ObjectKind::Apple, ObjectKind::Lemon, ObjectKind::Soap];

    pub fn from_id(id: u32) -> Option<Self> {
        Self::ALL.get(id as usize).copied()
    }

    /// The word naming it in instructions.
    pub fn word(self) -> &'static str {
        match self {
            ObjectKind::Apple => "apple",
            ObjectKind::Lemon => "lemon",
            ObjectKind::Soap => "soap",
        }
    }
}

/// What the robot is asked to do. The discriminant is the id stored in datasets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[repr(u32)]
pub enum Task {
    Reach = 0,
    Lift = 1,
    MoveLeft = 2,
    MoveRight = 3,
    ReachLift = 4,
    ReachLiftInsert = 5,
    ReachLiftInsertClose = 6,
}

impl Task {
    pub const ALL: [Task; 7] = [
        Task::Reach,
        Task::Lift,
        Task::MoveLeft,
        Task::MoveRight,
        Task::ReachLift,
        Task::ReachLiftInsert,
        Task::ReachLiftInsertClose,
    ];

    pub fn from_id(id: u32) -> Option<Self> {
        Self::ALL.get(id as usize).copied()
    }

    /// The instruction's action words ("move left"), for the tasks that have language.
    pub fn words(self) -> &'static [&'static str] {
        match self {
            Task::Reach => &["reach"],
            Task::Lift => &["lift"],
            Task::MoveLeft => &["move", "left"],
            Task::MoveRight => &["move", "right"],
            Task::ReachLift | Task::ReachLiftInsert | Task::ReachLiftInsertClose => &[],
        }
    }
}

/// One object in the scene: its kind and its pose (x, y, z in metres; quaternion x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    pub kind: ObjectKind,
    pub pose: [f32; 7],
}

/// A whole scene, as placed before the first control step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// The seed the scene was drawn from.
    pub seed: u64,
    pub task: Task,
    /// 1..=MAX_OBJECTS objects; `objects[target]` is the one the instruction names.
    pub objects: Vec<Placement>,
    pub target: usize,
    /// Cabinet position (x, y, z of its base centre) and the drawer's opening (m), when present.
    pub drawer: Option<[f32; 4]>,
    /// Robot base position (x, y, z).
    pub robot_base: [f32; 3],
}
