//! The 36 dataset presets of spec §5 and how each draws its scenes from a seed.
//!
//! Scene `index` of a seed is drawn from its own ChaCha8 stream, seeded by a domain-tagged mix of
//! (stream, seed, index, attempt), so training and test scenes never coincide
//! (docs/dataset-format.md, "Splits").

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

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

/// One of the 36 presets: an entry of `PRESETS`, so a value always names a real one. Its
/// name (`Display`, `FromStr`, serde) is the one dataset folders, grids, `results/` and
/// `models/models.json` use.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Preset(u8);

/// A name that is none of the presets'; the message lists them.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown preset `{name}`; the presets are: {}", listed())]
pub struct UnknownPreset {
    pub name: String,
}

fn listed() -> String {
    Preset::names().collect::<Vec<_>>().join(", ")
}

/// Every preset (name, tasks drawn in turn, layout), in the spec's order: the 24 language
/// presets (task set x scene complexity), then the 12 drawer presets (task length x position
/// variability). The one table of preset names.
const PRESETS: [(&str, &[Task], Layout); 36] = {
    use Task::*;
    const FIXED: Layout = Layout::Tabletop(Complexity::Fixed);
    const RANDOM: Layout = Layout::Tabletop(Complexity::Random);
    const ONE: Layout = Layout::Tabletop(Complexity::Distractors(1));
    const TWO: Layout = Layout::Tabletop(Complexity::Distractors(2));
    const VAR1: Layout = Layout::Drawer(Variability::Var1);
    const VAR2: Layout = Layout::Drawer(Variability::Var2);
    const VAR3: Layout = Layout::Drawer(Variability::Var3);
    const RIGHT_LIFT: &[Task] = &[MoveRight, Lift];
    const RIGHT_LEFT_LIFT: &[Task] = &[MoveRight, MoveLeft, Lift];
    [
        ("reach-fixed", &[Reach], FIXED),
        ("reach-random", &[Reach], RANDOM),
        ("reach-1distractor", &[Reach], ONE),
        ("reach-2distractors", &[Reach], TWO),
        ("left-fixed", &[MoveLeft], FIXED),
        ("left-random", &[MoveLeft], RANDOM),
        ("left-1distractor", &[MoveLeft], ONE),
        ("left-2distractors", &[MoveLeft], TWO),
        ("right-fixed", &[MoveRight], FIXED),
        ("right-random", &[MoveRight], RANDOM),
        ("right-1distractor", &[MoveRight], ONE),
        ("right-2distractors", &[MoveRight], TWO),
        ("lift-fixed", &[Lift], FIXED),
        ("lift-random", &[Lift], RANDOM),
        ("lift-1distractor", &[Lift], ONE),
        ("lift-2distractors", &[Lift], TWO),
        ("right-lift-fixed", RIGHT_LIFT, FIXED),
        ("right-lift-random", RIGHT_LIFT, RANDOM),
        ("right-lift-1distractor", RIGHT_LIFT, ONE),
        ("right-lift-2distractors", RIGHT_LIFT, TWO),
        ("right-left-lift-fixed", RIGHT_LEFT_LIFT, FIXED),
        ("right-left-lift-random", RIGHT_LEFT_LIFT, RANDOM),
        ("right-left-lift-1distractor", RIGHT_LEFT_LIFT, ONE),
        ("right-left-lift-2distractors", RIGHT_LEFT_LIFT, TWO),
        ("reach-var1", &[Reach], VAR1),
        ("reach-var2", &[Reach], VAR2),
        ("reach-var3", &[Reach], VAR3),
        ("reach-lift-var1", &[ReachLift], VAR1),
        ("reach-lift-var2", &[ReachLift], VAR2),
        ("reach-lift-var3", &[ReachLift], VAR3),
        ("reach-lift-insert-var1", &[ReachLiftInsert], VAR1),
        ("reach-lift-insert-var2", &[ReachLiftInsert], VAR2),
        ("reach-lift-insert-var3", &[ReachLiftInsert], VAR3),
        (
            "reach-lift-insert-close-var1",
            &[ReachLiftInsertClose],
            VAR1,
        ),
        (
            "reach-lift-insert-close-var2",
            &[ReachLiftInsertClose],
            VAR2,
        ),
        (
            "reach-lift-insert-close-var3",
            &[ReachLiftInsertClose],
            VAR3,
        ),
    ]
};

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
    pub fn all() -> impl ExactSizeIterator<Item = Preset> + Clone {
        (0..PRESETS.len() as u8).map(Preset)
    }

    /// Every preset's name, in the order of `all`.
    pub fn names() -> impl ExactSizeIterator<Item = &'static str> + Clone {
        PRESETS.iter().map(|(name, _, _)| *name)
    }

    pub fn from_name(name: &str) -> Result<Preset, UnknownPreset> {
        Self::all()
            .find(|p| p.name() == name)
            .ok_or_else(|| UnknownPreset {
                name: name.to_string(),
            })
    }

    pub fn name(self) -> &'static str {
        PRESETS[self.0 as usize].0
    }

    /// Tasks drawn in turn: scene `i` gets `tasks[i % len]`.
    pub fn tasks(self) -> &'static [Task] {
        PRESETS[self.0 as usize].1
    }

    pub fn layout(self) -> Layout {
        PRESETS[self.0 as usize].2
    }

    /// Whether its samples carry an instruction.
    pub fn has_language(&self) -> bool {
        matches!(self.layout(), Layout::Tabletop(_))
    }

    /// The task of scene `index`.
    pub fn task(&self, index: u64) -> Task {
        let tasks = self.tasks();
        tasks[(index % tasks.len() as u64) as usize]
    }

    /// Scene `index` (attempt `attempt`) of `seed` in `stream`, as placed before settling.
    pub fn draw_scene(&self, stream: Stream, seed: u64, index: u64, attempt: u64) -> Scene {
        let scene_seed = scene_seed(stream, seed, index, attempt);
        let mut rng = ChaCha8Rng::seed_from_u64(scene_seed);
        let (objects, drawer, robot_base) = match self.layout() {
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

impl std::str::FromStr for Preset {
    type Err = UnknownPreset;

    fn from_str(s: &str) -> Result<Self, UnknownPreset> {
        Self::from_name(s)
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The name, not the table index: a `{:?}` of a cell or a grid reads as its files do.
impl std::fmt::Debug for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Preset({:?})", self.name())
    }
}

impl Serialize for Preset {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Preset {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Self::from_name(&String::deserialize(d)?).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn there_are_36_presets_with_the_issue_names() {
        assert_eq!(Preset::all().len(), 36);
        for name in [
            "right-left-lift-2distractors",
            "reach-fixed",
            "reach-lift-insert-close-var3",
        ] {
            assert_eq!(Preset::from_name(name).unwrap().name(), name);
        }
        let err = Preset::from_name("lift-3distractors")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("`lift-3distractors`") && err.contains("reach-lift-var1"),
            "{err}"
        );
    }

    #[test]
    fn every_preset_reads_back_from_its_name_as_text_and_in_serde() {
        let mut names = std::collections::HashSet::new();
        for p in Preset::all() {
            assert!(names.insert(p.name()), "{p} twice");
            assert_eq!(p.to_string(), p.name());
            assert_eq!(p.to_string().parse::<Preset>().unwrap(), p);
            let json = serde_json::to_string(&p).unwrap();
            assert_eq!(json, format!("\"{p}\""));
            assert_eq!(serde_json::from_str::<Preset>(&json).unwrap(), p);
            // A name is its tasks, then its layout: the table's three columns agree.
            let tail = match p.layout() {
                Layout::Tabletop(Complexity::Fixed) => "-fixed",
                Layout::Tabletop(Complexity::Random) => "-random",
                Layout::Tabletop(Complexity::Distractors(1)) => "-1distractor",
                Layout::Tabletop(Complexity::Distractors(_)) => "-2distractors",
                Layout::Drawer(Variability::Var1) => "-var1",
                Layout::Drawer(Variability::Var2) => "-var2",
                Layout::Drawer(Variability::Var3) => "-var3",
            };
            let word = |t: &Task| match t {
                Task::MoveLeft => "left".to_string(),
                Task::MoveRight => "right".to_string(),
                t => serde_json::to_value(t)
                    .unwrap()
                    .as_str()
                    .unwrap()
                    .to_string(),
            };
            let head: Vec<String> = p.tasks().iter().map(word).collect();
            assert_eq!(format!("{}{tail}", head.join("-")), p.name(), "{p:?}");
        }
        let err = serde_json::from_str::<Preset>("\"reach-moon\"").unwrap_err();
        assert!(
            err.to_string().contains("unknown preset `reach-moon`"),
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
