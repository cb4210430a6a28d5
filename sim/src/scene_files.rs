//! One unseen scene as files a C/C++ program can use, and trajectories as CSV: what `mmvae
//! scene` writes and `mmvae replay` reads (docs/c-api.md, "From a scene to a verdict").
//!
//! A scene folder holds `scene.ppm` (the camera image, binary P6), `scene.png` (the same
//! image), `instruction.txt` (the instruction, one line; empty for tasks without language) and
//! `scene.json` ([`SceneFile`]: everything replay needs to rebuild the world).

use std::io;
use std::path::{Path, PathBuf};

use image::ImageEncoder as _;
use serde::{Deserialize, Serialize};

use crate::atomic::write_atomic;
use crate::presets::Preset;
use crate::scene::Scene;

/// `scene.json`: a test scene and how it was drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    pub preset: Preset,
    /// Seed of the test stream and index of the scene in it (`mmvae_sim::test_scene`).
    pub seed: u64,
    pub index: usize,
    pub instruction: String,
    pub scene: Scene,
}

#[derive(Debug, thiserror::Error)]
pub enum SceneFilesError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("{path}: not a scene file: {reason}")]
    SceneJson { path: PathBuf, reason: String },
    #[error("{path} line {line}: {reason}")]
    Csv {
        path: PathBuf,
        line: usize,
        reason: String,
    },
    #[error("{path}: no trajectory steps")]
    EmptyTrajectory { path: PathBuf },
}

fn io_error(path: &Path) -> impl FnOnce(io::Error) -> SceneFilesError + '_ {
    move |source| SceneFilesError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Draw test scene `index` of `seed` for `preset` and write its folder into `dir` (created if
/// missing). Returns what `scene.json` holds.
pub fn write_scene_dir(
    preset: &Preset,
    seed: u64,
    index: usize,
    dir: &Path,
) -> Result<SceneFile, SceneFilesError> {
    let scene = crate::test_scene(preset, seed, index);
    let image = crate::render(&scene);
    let file = SceneFile {
        preset: *preset,
        seed,
        index,
        instruction: crate::language::instruction(&scene).join(" "),
        scene,
    };
    std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    let write = |name: &str, bytes: &[u8]| {
        let path = dir.join(name);
        write_atomic(&path, bytes).map_err(io_error(&path))
    };
    let size = crate::camera::IMAGE_SIZE;
    let mut ppm = format!("P6\n{size} {size}\n255\n").into_bytes();
    ppm.extend_from_slice(&image);
    write("scene.ppm", &ppm)?;
    write("scene.png", &png(&image, size))?;
    write(
        "instruction.txt",
        format!("{}\n", file.instruction).as_bytes(),
    )?;
    let json = serde_json::to_string_pretty(&file).expect("a scene serialises");
    write("scene.json", json.as_bytes())?;
    Ok(file)
}

fn png(rgb: &[u8], size: usize) -> Vec<u8> {
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(
            rgb,
            size as u32,
            size as u32,
            image::ExtendedColorType::Rgb8,
        )
        .expect("an RGB image of the stated size encodes");
    out
}

/// Read `scene.json`; unknown keys and a malformed scene are errors naming the file.
pub fn read_scene_file(path: &Path) -> Result<SceneFile, SceneFilesError> {
    let text = std::fs::read_to_string(path).map_err(io_error(path))?;
    serde_json::from_str(&text).map_err(|e| SceneFilesError::SceneJson {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// The CSV header of a trajectory file: one row per 25 Hz step after it.
pub const CSV_HEADER: &str = "x,y,z,gripper";

/// A trajectory as CSV: the header, then x, y, z (m) and the gripper command per step.
pub fn trajectory_csv(steps: &[[f32; 4]]) -> String {
    let mut s = format!("{CSV_HEADER}\n");
    for p in steps {
        s += &format!("{},{},{},{}\n", p[0], p[1], p[2], p[3]);
    }
    s
}

/// Read a trajectory CSV: an optional header line, then four finite numbers per line; blank
/// lines are skipped. Errors name the file and line.
pub fn read_trajectory_csv(path: &Path) -> Result<Vec<[f32; 4]>, SceneFilesError> {
    let text = std::fs::read_to_string(path).map_err(io_error(path))?;
    let bad = |line: usize, reason: String| SceneFilesError::Csv {
        path: path.to_path_buf(),
        line,
        reason,
    };
    let mut steps = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || (i == 0 && line.replace(' ', "") == CSV_HEADER) {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != 4 {
            return Err(bad(
                i + 1,
                format!("{} values; a step has 4 ({CSV_HEADER})", fields.len()),
            ));
        }
        let mut step = [0f32; 4];
        for (v, f) in step.iter_mut().zip(&fields) {
            *v = f
                .parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(i + 1, format!("`{f}` is not a finite number")))?;
        }
        steps.push(step);
    }
    if steps.is_empty() {
        return Err(SceneFilesError::EmptyTrajectory {
            path: path.to_path_buf(),
        });
    }
    Ok(steps)
}
