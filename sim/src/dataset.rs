//! The on-disk dataset of `docs/dataset-format.md`: `dataset.json` plus safetensors shards.
//!
//! Writing is atomic per file, so an interrupted generation leaves only whole shards, and
//! `dataset.json` lists only shards that are complete.

use std::fs;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use crate::atomic::write_atomic;
use crate::scene::{ObjectKind, Placement, Scene, Task, MAX_OBJECTS};
use crate::settings::SimSettings;

/// Version of the generator and of this layout; bumped whenever the same seed would give other bytes.
pub const GENERATOR_VERSION: u32 = 1;
/// Values per trajectory step: x, y, z, gripper.
pub const STEP_DIM: usize = 4;
/// Name of the description file inside a dataset folder.
pub const META_FILE: &str = "dataset.json";

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: field `{field}`: {message}")]
    Meta {
        path: PathBuf,
        field: String,
        message: String,
    },
    #[error("{path}: {detail}")]
    Shard { path: PathBuf, detail: String },
}

/// One finished shard: its file name (inside the dataset folder) and sample count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardInfo {
    pub file: String,
    pub count: usize,
}

/// `dataset.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetMeta {
    pub generator_version: u32,
    pub preset: String,
    pub seed: u64,
    /// Demonstrations kept (sum of the shards' counts).
    pub count: usize,
    /// Demonstrations that failed their own success check and were dropped.
    pub discarded: usize,
    pub shard_size: usize,
    pub shards: Vec<ShardInfo>,
    /// Token id = index; index 0 is `<pad>`. Empty for presets without language.
    pub vocab: Vec<String>,
    pub image_size: usize,
    /// `T`: trajectories are stored padded to this many steps.
    pub max_traj_len: usize,
    /// `L`: token rows are stored padded to this many tokens.
    pub max_sentence_len: usize,
    pub sim: SimSettings,
}

/// One demonstration.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// u8 RGB, HWC, `image_size² · 3` bytes.
    pub image: Vec<u8>,
    /// The recorded steps (true length, at most `max_traj_len`).
    pub trajectory: Vec<[f32; STEP_DIM]>,
    /// The instruction's token ids (true length, no padding; empty without language).
    pub tokens: Vec<u32>,
    pub scene: Scene,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl DatasetMeta {
    /// Read and check `dir/dataset.json`; a malformed field is named in the error.
    pub fn read(dir: &Path) -> Result<Self, DatasetError> {
        let path = dir.join(META_FILE);
        let text = fs::read_to_string(&path).map_err(io_err(&path))?;
        let de = &mut serde_json::Deserializer::from_str(&text);
        let meta: DatasetMeta = serde_path_to_error::deserialize(de).map_err(|e| {
            let field = e.path().to_string();
            DatasetError::Meta {
                path: path.clone(),
                field,
                message: e.into_inner().to_string(),
            }
        })?;
        meta.check(&path)?;
        Ok(meta)
    }

    /// Write `dir/dataset.json` atomically.
    pub fn write(&self, dir: &Path) -> Result<(), DatasetError> {
        let path = dir.join(META_FILE);
        let json = serde_json::to_string_pretty(self).expect("plain data serialises");
        write_atomic(&path, json.as_bytes()).map_err(io_err(&path))
    }

    fn check(&self, path: &Path) -> Result<(), DatasetError> {
        let bad = |field: &str, message: String| DatasetError::Meta {
            path: path.to_path_buf(),
            field: field.into(),
            message,
        };
        if self.generator_version != GENERATOR_VERSION {
            return Err(bad(
                "generator_version",
                format!("{} is not {GENERATOR_VERSION}", self.generator_version),
            ));
        }
        let sum: usize = self.shards.iter().map(|s| s.count).sum();
        if sum != self.count {
            return Err(bad(
                "count",
                format!("{} but the shards hold {sum}", self.count),
            ));
        }
        if self.image_size == 0 || self.max_traj_len == 0 {
            return Err(bad(
                "image_size",
                "image_size and max_traj_len must be positive".into(),
            ));
        }
        if let Err(message) = self.sim.check() {
            let field = message.split(':').next().unwrap_or("sim").to_string();
            return Err(bad(&field, message));
        }
        if let Some(s) = self
            .shards
            .iter()
            .find(|s| s.file.contains(['/', '\\']) || s.file.starts_with('.'))
        {
            return Err(bad(
                "shards",
                format!("`{}` is not a plain file name", s.file),
            ));
        }
        Ok(())
    }
}

/// A dimension of a shard tensor: the shard's sample count, the dataset's image side, step
/// and word caps, or a constant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Dim {
    N,
    S,
    T,
    L,
    K(usize),
}

/// The tensors of a shard, in file order (docs/dataset-format.md, "Shards"; a test holds the
/// page to this list). The writer and the reader both go through it.
const SCHEMA: [(&str, Dtype, &[Dim]); 14] = {
    use Dim::*;
    [
        ("images", Dtype::U8, &[N, S, S, K(3)]),
        ("trajectories", Dtype::F32, &[N, T, K(STEP_DIM)]),
        ("trajectory_lengths", Dtype::U32, &[N]),
        ("tokens", Dtype::U32, &[N, L]),
        ("token_lengths", Dtype::U32, &[N]),
        ("scene.seed", Dtype::U64, &[N]),
        ("scene.task", Dtype::U32, &[N]),
        ("scene.object_count", Dtype::U32, &[N]),
        ("scene.object_kinds", Dtype::U32, &[N, K(MAX_OBJECTS)]),
        ("scene.object_poses", Dtype::F32, &[N, K(MAX_OBJECTS), K(7)]),
        ("scene.target", Dtype::U32, &[N]),
        ("scene.has_drawer", Dtype::U8, &[N]),
        ("scene.drawer", Dtype::F32, &[N, K(4)]),
        ("scene.robot_base", Dtype::F32, &[N, K(3)]),
    ]
};

fn shape(dims: &[Dim], n: usize, meta: &DatasetMeta) -> Vec<usize> {
    dims.iter()
        .map(|d| match *d {
            Dim::N => n,
            Dim::S => meta.image_size,
            Dim::T => meta.max_traj_len,
            Dim::L => meta.max_sentence_len,
            Dim::K(k) => k,
        })
        .collect()
}

fn le_bytes<T: Copy, const N: usize>(
    values: impl Iterator<Item = T>,
    to: fn(T) -> [u8; N],
) -> Vec<u8> {
    values.flat_map(to).collect()
}

/// The tensors of one shard in SCHEMA order, as owned little-endian bytes.
struct ShardTensors([Vec<u8>; SCHEMA.len()]);

impl ShardTensors {
    fn build(samples: &[Sample], meta: &DatasetMeta) -> Result<Self, String> {
        let (n, t, l, s) = (
            samples.len(),
            meta.max_traj_len,
            meta.max_sentence_len,
            meta.image_size,
        );
        let mut traj = Vec::with_capacity(n * t * STEP_DIM);
        let mut tokens = Vec::with_capacity(n * l);
        let mut kinds = Vec::with_capacity(n * MAX_OBJECTS);
        let mut poses = Vec::with_capacity(n * MAX_OBJECTS * 7);
        for (i, x) in samples.iter().enumerate() {
            if x.image.len() != s * s * 3 {
                return Err(format!(
                    "sample {i}: image has {} bytes, not {}",
                    x.image.len(),
                    s * s * 3
                ));
            }
            let last = *x
                .trajectory
                .last()
                .ok_or(format!("sample {i}: empty trajectory"))?;
            if x.trajectory.len() > t {
                return Err(format!(
                    "sample {i}: trajectory of {} steps exceeds {t}",
                    x.trajectory.len()
                ));
            }
            // Padding holds the last step: a decoder trained on it ends in a hold, not a jump.
            traj.extend(
                x.trajectory
                    .iter()
                    .chain(std::iter::repeat_n(&last, t - x.trajectory.len()))
                    .flatten(),
            );
            if x.tokens.len() > l {
                return Err(format!("sample {i}: {} tokens exceed {l}", x.tokens.len()));
            }
            tokens.extend(
                x.tokens
                    .iter()
                    .copied()
                    .chain(std::iter::repeat_n(0, l - x.tokens.len())),
            );
            let objs = &x.scene.objects;
            if objs.is_empty() || objs.len() > MAX_OBJECTS || x.scene.target >= objs.len() {
                return Err(format!(
                    "sample {i}: {} objects, target {}",
                    objs.len(),
                    x.scene.target
                ));
            }
            for k in 0..MAX_OBJECTS {
                let o = objs.get(k);
                kinds.push(o.map_or(0, |o| o.kind as u32));
                poses.extend(o.map_or([0.0; 7], |o| o.pose));
            }
        }
        let u32s = |v: Vec<u32>| le_bytes(v.into_iter(), u32::to_le_bytes);
        let f32s = |v: Vec<f32>| le_bytes(v.into_iter(), f32::to_le_bytes);
        let per = |f: &dyn Fn(&Sample) -> u32| u32s(samples.iter().map(f).collect());
        let drawer = samples
            .iter()
            .flat_map(|x| x.scene.drawer.unwrap_or([0.0; 4]))
            .collect();
        Ok(Self([
            samples
                .iter()
                .flat_map(|x| x.image.iter().copied())
                .collect(),
            f32s(traj),
            per(&|x| x.trajectory.len() as u32),
            u32s(tokens),
            per(&|x| x.tokens.len() as u32),
            le_bytes(samples.iter().map(|x| x.scene.seed), u64::to_le_bytes),
            per(&|x| x.scene.task as u32),
            per(&|x| x.scene.objects.len() as u32),
            u32s(kinds),
            f32s(poses),
            per(&|x| x.scene.target as u32),
            samples
                .iter()
                .map(|x| x.scene.drawer.is_some() as u8)
                .collect(),
            f32s(drawer),
            f32s(samples.iter().flat_map(|x| x.scene.robot_base).collect()),
        ]))
    }
}

/// Write one shard file atomically. Every sample must fit the sizes in `meta`.
pub fn write_shard(
    path: &Path,
    samples: &[Sample],
    meta: &DatasetMeta,
) -> Result<(), DatasetError> {
    let shard_err = |detail: String| DatasetError::Shard {
        path: path.to_path_buf(),
        detail,
    };
    let tensors = ShardTensors::build(samples, meta).map_err(shard_err)?;
    let views = SCHEMA
        .iter()
        .zip(&tensors.0)
        .map(|((name, dtype, dims), bytes)| {
            let view = TensorView::new(*dtype, shape(dims, samples.len(), meta), bytes)?;
            Ok((*name, view))
        })
        .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()
        .map_err(|e| shard_err(e.to_string()))?;
    let bytes = safetensors::serialize(views, None).map_err(|e| shard_err(e.to_string()))?;
    write_atomic(path, &bytes).map_err(io_err(path))
}

/// A shard's tensors in SCHEMA order, each checked for dtype and shape.
fn columns<'a>(
    st: &SafeTensors<'a>,
    n: usize,
    meta: &DatasetMeta,
) -> Result<[&'a [u8]; SCHEMA.len()], String> {
    let mut out = [&[][..]; SCHEMA.len()];
    for (slot, (name, dtype, dims)) in out.iter_mut().zip(SCHEMA) {
        let want = shape(dims, n, meta);
        let v = st
            .tensor(name)
            .map_err(|e| format!("tensor `{name}`: {e}"))?;
        if v.dtype() != dtype || v.shape() != want {
            return Err(format!(
                "tensor `{name}` is {:?} {:?}, expected {dtype:?} {want:?}",
                v.dtype(),
                v.shape()
            ));
        }
        *slot = v.data();
    }
    Ok(out)
}

fn u32s(b: &[u8]) -> Vec<u32> {
    b.chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn f32s(b: &[u8]) -> Vec<f32> {
    u32s(b).into_iter().map(f32::from_bits).collect()
}

fn decode_shard(bytes: &[u8], n: usize, meta: &DatasetMeta) -> Result<Vec<Sample>, String> {
    let st = SafeTensors::deserialize(bytes).map_err(|e| e.to_string())?;
    let (t, l, s) = (meta.max_traj_len, meta.max_sentence_len, meta.image_size);
    let [images, traj, traj_len, tokens, tok_len, seeds, task, count, kinds, poses, target, has_drawer, drawer, base] =
        columns(&st, n, meta)?;
    let (traj, traj_len, tokens, tok_len) =
        (f32s(traj), u32s(traj_len), u32s(tokens), u32s(tok_len));
    let (task, count, kinds, poses) = (u32s(task), u32s(count), u32s(kinds), f32s(poses));
    let (target, drawer, base) = (u32s(target), f32s(drawer), f32s(base));
    (0..n)
        .map(|i| {
            let (tl, kl, oc) = (traj_len[i] as usize, tok_len[i] as usize, count[i] as usize);
            if tl == 0
                || tl > t
                || kl > l
                || oc == 0
                || oc > MAX_OBJECTS
                || target[i] as usize >= oc
            {
                return Err(format!("sample {i}: lengths or counts out of range"));
            }
            let objects = (0..oc)
                .map(|k| {
                    let j = i * MAX_OBJECTS + k;
                    let kind = ObjectKind::from_id(kinds[j])
                        .ok_or(format!("sample {i}: object kind {}", kinds[j]))?;
                    let pose: [f32; 7] = poses[j * 7..j * 7 + 7].try_into().expect("7 values");
                    Ok(Placement { kind, pose })
                })
                .collect::<Result<Vec<_>, String>>()?;
            Ok(Sample {
                image: images[i * s * s * 3..(i + 1) * s * s * 3].to_vec(),
                trajectory: traj[i * t * STEP_DIM..]
                    .chunks_exact(STEP_DIM)
                    .take(tl)
                    .map(|c| c.try_into().expect("4 values"))
                    .collect(),
                tokens: tokens[i * l..i * l + kl].to_vec(),
                scene: Scene {
                    seed: u64::from_le_bytes(seeds[i * 8..i * 8 + 8].try_into().expect("8 bytes")),
                    task: Task::from_id(task[i])
                        .ok_or(format!("sample {i}: task id {}", task[i]))?,
                    objects,
                    target: target[i] as usize,
                    drawer: (has_drawer[i] != 0)
                        .then(|| drawer[i * 4..i * 4 + 4].try_into().expect("4 values")),
                    robot_base: base[i * 3..i * 3 + 3].try_into().expect("3 values"),
                },
            })
        })
        .collect()
}

/// Read one shard, checking it against `meta` and its expected sample count.
pub fn read_shard(
    path: &Path,
    count: usize,
    meta: &DatasetMeta,
) -> Result<Vec<Sample>, DatasetError> {
    let bytes = fs::read(path).map_err(io_err(path))?;
    decode_shard(&bytes, count, meta).map_err(|detail| DatasetError::Shard {
        path: path.to_path_buf(),
        detail,
    })
}

/// A dataset folder, opened.
#[derive(Debug, Clone)]
pub struct Dataset {
    pub dir: PathBuf,
    pub meta: DatasetMeta,
}

impl Dataset {
    pub fn open(dir: &Path) -> Result<Self, DatasetError> {
        Ok(Self {
            dir: dir.to_path_buf(),
            meta: DatasetMeta::read(dir)?,
        })
    }

    /// Every sample, shard after shard.
    pub fn load_all(&self) -> Result<Vec<Sample>, DatasetError> {
        let mut all = Vec::with_capacity(self.meta.count);
        for s in &self.meta.shards {
            all.extend(read_shard(&self.dir.join(&s.file), s.count, &self.meta)?);
        }
        Ok(all)
    }
}

/// Several dataset folders read as one training set (one model for several presets): every
/// sample, folder after folder in the order given, and one description of them all. The facts
/// a model takes from its data must agree across the folders (the vocabulary, the image size);
/// the stored lengths are the largest of any folder, `preset` joins the presets with `+`,
/// `count` and `discarded` are sums. `shards` is empty: the description names no folder.
pub fn load_together(dirs: &[PathBuf]) -> Result<(DatasetMeta, Vec<Sample>), DatasetError> {
    let Some((first_dir, rest)) = dirs.split_first() else {
        return Err(DatasetError::Meta {
            path: PathBuf::new(),
            field: "--data".into(),
            message: "no dataset folder given".into(),
        });
    };
    let first = Dataset::open(first_dir)?;
    let mut samples = first.load_all()?;
    let mut meta = DatasetMeta {
        shards: Vec::new(),
        ..first.meta.clone()
    };
    for dir in rest {
        let d = Dataset::open(dir)?;
        let differs = |field: &str| DatasetError::Meta {
            path: dir.join(META_FILE),
            field: field.into(),
            message: format!("differs from {}'s", first_dir.join(META_FILE).display()),
        };
        if d.meta.vocab != first.meta.vocab {
            return Err(differs("vocab"));
        }
        if d.meta.image_size != first.meta.image_size {
            return Err(differs("image_size"));
        }
        samples.extend(d.load_all()?);
        meta.preset = format!("{}+{}", meta.preset, d.meta.preset);
        meta.count += d.meta.count;
        meta.discarded += d.meta.discarded;
        meta.max_traj_len = meta.max_traj_len.max(d.meta.max_traj_len);
        meta.max_sentence_len = meta.max_sentence_len.max(d.meta.max_sentence_len);
    }
    Ok((meta, samples))
}

/// File name of shard `index`.
pub fn shard_file_name(index: usize) -> String {
    format!("shard-{index:05}.safetensors")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// docs/dataset-format.md's shard table lists exactly SCHEMA: names, dtypes and shapes in
    /// file order.
    #[test]
    fn the_format_page_lists_the_shard_schema() {
        let page = include_str!("../../docs/dataset-format.md");
        let section = &page[page.find("## Shards").unwrap()..page.find("## Splits").unwrap()];
        let documented: Vec<(String, String, String)> = section
            .lines()
            .filter(|l| l.starts_with("| `"))
            .map(|l| {
                let cells: Vec<&str> = l.trim_matches('|').split('|').map(str::trim).collect();
                let unquote = |c: &str| c.trim_matches('`').to_string();
                (unquote(cells[0]), cells[1].to_string(), unquote(cells[2]))
            })
            .collect();
        let code: Vec<(String, String, String)> = SCHEMA
            .iter()
            .map(|(name, dtype, dims)| {
                let dims: Vec<String> = dims
                    .iter()
                    .map(|d| match d {
                        Dim::K(k) => k.to_string(),
                        other => format!("{other:?}"),
                    })
                    .collect();
                (
                    name.to_string(),
                    format!("{dtype:?}"),
                    format!("[{}]", dims.join(", ")),
                )
            })
            .collect();
        assert_eq!(documented, code);
    }
}
