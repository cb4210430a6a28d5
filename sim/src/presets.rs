//! The 36 dataset presets of spec §5 and how each draws its scenes from a seed.
//!
//! Scene `index` of a seed is drawn from its own ChaCha8 stream, seeded by a domain-tagged mix of
//! (stream, seed, index, attempt), so training and test scenes never coincide
//! (docs/dataset-format.md, "Splits").

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::scene::{ObjectKind, Placement, Scene, Task};
use crate::world::DROP_Z;

/// Robot base of every preset but the `var3` ones (spec §4).
pub const ROBOT_BASE: [f32; 3] = [-0.6, 0.0, 0.0];
/// Drawer opening at the start (fully open, spec §4).
pub const DRAWER_OPEN: f32 = 0.13;
/// Spawn area of the tabletop presets (world x, y). spec §4 says x in [0, 0.24], but with the
/// base at x = -0.6 and the gripper pointing down the Panda reaches x <= 0.20 only (elbow
/// stretched), and a move of 0.22 m to the side less still; the same 24 cm span is moved
/// toward the robot so that every task stays reachable (docs/sim.md).
pub const SPAWN_X: (f32, f32) = (-0.14, 0.10);
pub const SPAWN_Y: (f32, f32) = (-0.12, 0.12);
/// Cabinet front x range: the spec's [0.25, 0.29] moved 11 cm closer, for the same reason.
pub const CABINET_X: (f32, f32) = (0.14, 0.18);
/// Smallest distance between two objects' centres at spawn, metres.
pub const MIN_SEPARATION: f32 = 0.1;

/// How many objects and where (the 24 language presets).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Complexity {
    Fixed,
    Random,
    Distractors(usize),
}

/// Position variability of the 12 task-length presets (spec §5).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variability {
    /// Object and drawer vary along x only.
    Var1,
    /// Along x and y.
    Var2,
    /// As Var2, and the robot base moves along y by 40 cm.
    Var3,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    Tabletop(Complexity),
    Drawer(Variability),
}

/// One of the 36 presets.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Preset {
    pub name: String,
    /// Tasks drawn in turn: scene `i` gets `tasks[i % len]`.
    pub tasks: Vec<Task>,
    pub layout: Layout,
}

#[derive(Debug, thiserror::Error)]
#[error("unknown preset `{name}`; the presets are: {}", known.join(", "))]
pub struct UnknownPreset {
    pub name: String,
    pub known: Vec<String>,
}

const TASK_SETS: [(&str, &[Task]); 6] = [
    ("reach", &[Task::Reach]),
    ("left", &[Task::MoveLeft]),
    ("right", &[Task::MoveRight]),
    ("lift", &[Task::Lift]),
    ("right-lift", &[Task::MoveRight, Task::Lift]),
    (
        "right-left-lift",
        &[Task::MoveRight, Task::MoveLeft, Task::Lift],
    ),
];
const COMPLEXITIES: [(&str, Complexity); 4] = [
    ("fixed", Complexity::Fixed),
    ("random", Complexity::Random),
    ("1distractor", Complexity::Distractors(1)),
    ("2distractors", Complexity::Distractors(2)),
];
const LENGTHS: [(&str, Task); 4] = [
    ("reach", Task::Reach),
    ("reach-lift", Task::ReachLift),
    ("reach-lift-insert", Task::ReachLiftInsert),
    ("reach-lift-insert-close", Task::ReachLiftInsertClose),
];
const VARIABILITIES: [(&str, Variability); 3] = [
    ("var1", Variability::Var1),
    ("var2", Variability::Var2),
    ("var3", Variability::Var3),
];

/// Which seed stream a scene comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    Train,
    Test,
}

/// SplitMix64 finaliser: a well-mixed 64-bit hash step.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The seed of one scene: the stream's domain tag, the dataset seed, the index and the attempt.
pub fn scene_seed(stream: Stream, seed: u64, index: u64, attempt: u64) -> u64 {
    let tag = match stream {
        Stream::Train => 0x7472_6169_6e00_0000,
        Stream::Test => 0x7465_7374_0000_0000,
    };
    [seed, index, attempt]
        .into_iter()
        .fold(mix(tag), |h, v| mix(h ^ mix(v)))
}

fn placement(kind: ObjectKind, x: f32, y: f32) -> Placement {
    Placement {
        kind,
        pose: [x, y, DROP_Z, 0.0, 0.0, 0.0, 1.0],
    }
}

/// `count` distinct kinds at random positions in the x/y ranges, at least MIN_SEPARATION apart.
fn scatter(rng: &mut ChaCha8Rng, count: usize, xs: (f32, f32), ys: (f32, f32)) -> Vec<Placement> {
    let mut kinds = ObjectKind::ALL.to_vec();
    let mut out: Vec<Placement> = Vec::with_capacity(count);
    while out.len() < count {
        let kind = kinds.remove(rng.random_range(0..kinds.len()));
        let mut p;
        loop {
            p = placement(
                kind,
                rng.random_range(xs.0..=xs.1),
                rng.random_range(ys.0..=ys.1),
            );
            let far = |o: &Placement| {
                (o.pose[0] - p.pose[0]).hypot(o.pose[1] - p.pose[1]) >= MIN_SEPARATION
            };
            if out.iter().all(far) {
                break;
            }
        }
        out.push(p);
    }
    out
}

impl Preset {
    /// All 36, in the spec's order: the 24 language presets, then the 12 drawer presets.
    pub fn all() -> Vec<Preset> {
        let tabletop = TASK_SETS.iter().flat_map(|(t, tasks)| {
            COMPLEXITIES.iter().map(move |(c, cx)| Preset {
                name: format!("{t}-{c}"),
                tasks: tasks.to_vec(),
                layout: Layout::Tabletop(*cx),
            })
        });
        let drawer = LENGTHS.iter().flat_map(|(t, task)| {
            VARIABILITIES.iter().map(move |(v, var)| Preset {
                name: format!("{t}-{v}"),
                tasks: vec![*task],
                layout: Layout::Drawer(*var),
            })
        });
        tabletop.chain(drawer).collect()
    }

    pub fn from_name(name: &str) -> Result<Preset, UnknownPreset> {
        Self::all()
            .into_iter()
            .find(|p| p.name == name)
            .ok_or_else(|| UnknownPreset {
                name: name.to_string(),
                known: Self::all().into_iter().map(|p| p.name).collect(),
            })
    }

    /// Whether its samples carry an instruction.
    pub fn has_language(&self) -> bool {
        matches!(self.layout, Layout::Tabletop(_))
    }

    /// The task of scene `index`.
    pub fn task(&self, index: u64) -> Task {
        self.tasks[(index % self.tasks.len() as u64) as usize]
    }

    /// Scene `index` (attempt `attempt`) of `seed` in `stream`, as placed before settling.
    pub fn draw_scene(&self, stream: Stream, seed: u64, index: u64, attempt: u64) -> Scene {
        let scene_seed = scene_seed(stream, seed, index, attempt);
        let mut rng = ChaCha8Rng::seed_from_u64(scene_seed);
        let (objects, drawer, robot_base) = match self.layout {
            Layout::Tabletop(c) => {
                let objects = match c {
                    Complexity::Fixed => {
                        let kind = ObjectKind::ALL[rng.random_range(0..3)];
                        vec![placement(kind, 0.0, 0.0)]
                    }
                    Complexity::Random => scatter(&mut rng, 1, SPAWN_X, SPAWN_Y),
                    Complexity::Distractors(n) => scatter(&mut rng, n + 1, SPAWN_X, SPAWN_Y),
                };
                (objects, None, ROBOT_BASE)
            }
            Layout::Drawer(v) => {
                // The object stays in front of the open drawer (its handle is at x >= -0.01).
                let ys = if v == Variability::Var1 {
                    (0.0, 0.0)
                } else {
                    (-0.1, 0.1)
                };
                let objects = scatter(&mut rng, 1, (-0.27, -0.07), ys);
                let dy = rng.random_range(ys.0..=ys.1);
                let drawer = [
                    rng.random_range(CABINET_X.0..=CABINET_X.1),
                    dy,
                    0.0,
                    DRAWER_OPEN,
                ];
                let by = match v {
                    Variability::Var3 => rng.random_range(-0.2..=0.2),
                    _ => 0.0,
                };
                (objects, Some(drawer), [ROBOT_BASE[0], by, ROBOT_BASE[2]])
            }
        };
        Scene {
            seed: scene_seed,
            task: self.task(index),
            objects,
            target: 0,
            drawer,
            robot_base,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn there_are_36_presets_with_the_issue_names() {
        let all = Preset::all();
        assert_eq!(all.len(), 36);
        for name in [
            "right-left-lift-2distractors",
            "reach-fixed",
            "reach-lift-insert-close-var3",
        ] {
            assert_eq!(Preset::from_name(name).unwrap().name, name);
        }
        let err = Preset::from_name("lift-3distractors")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("lift-3distractors") && err.contains("reach-lift-var1"),
            "{err}"
        );
    }

    #[test]
    fn train_and_test_streams_differ_and_repeat() {
        let p = Preset::from_name("lift-random").unwrap();
        let a = p.draw_scene(Stream::Train, 5, 3, 0);
        assert_eq!(a, p.draw_scene(Stream::Train, 5, 3, 0));
        assert_ne!(a, p.draw_scene(Stream::Test, 5, 3, 0));
        assert_ne!(a, p.draw_scene(Stream::Train, 5, 4, 0));
    }

    #[test]
    fn distractor_scenes_hold_distinct_separated_objects() {
        let p = Preset::from_name("reach-2distractors").unwrap();
        for i in 0..50 {
            let s = p.draw_scene(Stream::Train, 1, i, 0);
            assert_eq!(s.objects.len(), 3);
            let kinds: std::collections::HashSet<_> =
                s.objects.iter().map(|o| o.kind as u32).collect();
            assert_eq!(kinds.len(), 3);
            for (a, b) in [(0, 1), (0, 2), (1, 2)] {
                let (p, q) = (s.objects[a].pose, s.objects[b].pose);
                assert!((p[0] - q[0]).hypot(p[1] - q[1]) >= MIN_SEPARATION);
            }
        }
    }
}
