//! Episode pictures for `mmvae eval --render K`: per test scene, a PNG of the model's camera
//! image enlarged with the generated trajectory projected through the camera model, the
//! executed grasp-point path, the named object ringed, and the instruction and verdict written
//! below; and an animated GIF of the executed episode seen from the camera.

use std::path::{Path, PathBuf};

use image::codecs::gif::{GifEncoder, Repeat};
use image::{imageops, Delay, Frame, RgbImage};
use mmvae_runtime::{Model, Session};
use mmvae_sim::camera::{Camera, IMAGE_SIZE};
use mmvae_sim::episode::{film, Episode, Filming};
use mmvae_sim::presets::Preset;
use mmvae_sim::scene::Scene;
use mmvae_sim::success::Verdict;
use plotters::prelude::*;

use crate::eval::{generate_trajectory, per_scene, Plan, SceneInputs};
use crate::plot::{draw_on, write_png, Area, SANS};

/// The picture's camera image is the 64 px model input enlarged this much (512 px).
pub const SCALE: usize = 8;
/// The generated trajectory while its gripper command is open, and closed.
pub const PLANNED_OPEN: RGBColor = RGBColor(40, 220, 60);
pub const PLANNED_CLOSED: RGBColor = RGBColor(235, 30, 30);
/// The measured grasp point along the execution.
pub const EXECUTED: RGBColor = RGBColor(0, 200, 255);
/// The ring around the object the instruction names.
pub const TARGET: RGBColor = RGBColor(255, 0, 255);
/// Height of the text band under the camera image, pixels.
const BAND: u32 = 96;
/// The GIF's frames are the filmed ones enlarged this much.
const GIF_SCALE: u32 = 2;

/// What one picture shows.
pub struct Scenario<'a> {
    /// The model's camera image, IMAGE_SIZE² HWC RGB.
    pub image: &'a [u8],
    /// Generated steps (x, y, z, gripper), as executed (the first `steps`).
    pub planned: &'a [[f32; 4]],
    /// Measured grasp points of the execution.
    pub executed: &'a [[f32; 3]],
    /// Centre of the named object before the episode.
    pub target: [f32; 3],
    /// Lines of text under the image.
    pub caption: Vec<String>,
}

/// Pixel (x, y) of a world point in a `side`² image of the default camera; None behind the
/// camera or far outside the image (a grasp point up near the lens projects to millions of
/// pixels, which no line drawing survives).
fn pixel(camera: &Camera, p: [f32; 3], side: usize) -> Option<(i32, i32)> {
    let (row, col) = camera.project(p, side)?;
    let near = -(side as f32)..2.0 * side as f32;
    (near.contains(&row) && near.contains(&col)).then(|| (col.floor() as i32, row.floor() as i32))
}

/// Draw the segments of `points` whose both ends are in view.
fn draw_path(root: &Area, points: &[Option<(i32, i32)>], style: ShapeStyle) -> anyhow::Result<()> {
    for w in points.windows(2) {
        if let [Some(a), Some(b)] = *w {
            root.draw(&PathElement::new(vec![a, b], style))?;
        }
    }
    Ok(())
}

/// The episode picture: the camera image enlarged SCALE times with the paths drawn over it.
pub fn picture(s: &Scenario) -> anyhow::Result<RgbImage> {
    let small = RgbImage::from_raw(IMAGE_SIZE as u32, IMAGE_SIZE as u32, s.image.to_vec())
        .ok_or_else(|| anyhow::anyhow!("the camera image is not {IMAGE_SIZE}² RGB"))?;
    let side = (IMAGE_SIZE * SCALE) as u32;
    let mut img = RgbImage::from_pixel(side, side + BAND, image::Rgb([255; 3]));
    let big = imageops::resize(&small, side, side, imageops::FilterType::Nearest);
    imageops::replace(&mut img, &big, 0, 0);
    let camera = Camera::default();
    let px = |p: [f32; 3]| pixel(&camera, p, side as usize);
    draw_on(img, |root| {
        // The executed path wide under the planned one: a halo where the arm followed the plan.
        let executed: Vec<_> = s.executed.iter().map(|&p| px(p)).collect();
        draw_path(root, &executed, EXECUTED.stroke_width(7))?;
        if let Some((x, y)) = px(s.target) {
            root.draw(&Circle::new((x, y), 22, TARGET.stroke_width(3)))?;
        }
        for w in s.planned.windows(2) {
            let colour = if w[1][3] > 0.0 {
                PLANNED_OPEN
            } else {
                PLANNED_CLOSED
            };
            let ends = [w[0], w[1]].map(|p| px([p[0], p[1], p[2]]));
            draw_path(root, &ends, colour.stroke_width(3))?;
        }
        if let Some(&[x, y, z, _]) = s.planned.first() {
            if let Some(p) = px([x, y, z]) {
                root.draw(&Circle::new(p, 4, PLANNED_OPEN.filled()))?;
            }
        }
        caption(root, side as i32, &s.caption)
    })
}

/// The text band: the caption lines, then a legend of the colours.
fn caption(root: &Area, top: i32, lines: &[String]) -> anyhow::Result<()> {
    let text = TextStyle::from((SANS, 17)).color(&BLACK);
    for (i, line) in lines.iter().enumerate() {
        root.draw(&Text::new(
            line.as_str(),
            (10, top + 8 + 22 * i as i32),
            &text,
        ))?;
    }
    let y = top + BAND as i32 - 18;
    let small = TextStyle::from((SANS, 14)).color(&BLACK);
    let legend = [
        (PLANNED_OPEN, "planned, open"),
        (PLANNED_CLOSED, "closed"),
        (EXECUTED, "executed grasp point"),
        (TARGET, "named object"),
    ];
    let mut x = 10;
    for (colour, name) in legend {
        root.draw(&PathElement::new(
            vec![(x, y), (x + 18, y)],
            colour.stroke_width(4),
        ))?;
        root.draw(&Text::new(name, (x + 24, y - 8), &small))?;
        x += 40 + root.estimate_text_size(name, &small)?.0 as i32;
    }
    Ok(())
}

/// An animated GIF of `frames` (`every` control steps of 40 ms apart), enlarged, with the
/// executed path so far drawn in; loops forever.
pub fn animation(episode: &Episode, filming: &Filming) -> anyhow::Result<Vec<u8>> {
    let camera = Camera::default();
    let side = filming.size * GIF_SCALE as usize;
    let delay = Delay::from_numer_denom_ms(40 * filming.every.max(1) as u32, 1);
    let mut frames = Vec::with_capacity(episode.frames.len());
    for (k, f) in episode.frames.iter().enumerate() {
        let big = imageops::resize(f, side as u32, side as u32, imageops::FilterType::Nearest);
        let done = (k * filming.every.max(1) + 1).min(episode.path.len());
        let trail: Vec<_> = episode.path[..done]
            .iter()
            .map(|&p| pixel(&camera, p, side))
            .collect();
        let img = draw_on(big, |root| {
            draw_path(root, &trail, EXECUTED.stroke_width(2))
        })?;
        let rgba = image::DynamicImage::ImageRgb8(img).into_rgba8();
        frames.push(Frame::from_parts(rgba, 0, 0, delay));
    }
    let mut gif = Vec::new();
    {
        // Speed 10 of 1..=30: NeuQuant at its default (1) takes seconds a frame.
        let mut enc = GifEncoder::new_with_speed(&mut gif, 10);
        enc.set_repeat(Repeat::Infinite)?;
        enc.encode_frames(frames)?;
    }
    Ok(gif)
}

/// Two caption lines: "success" or "failure" under each protocol; the object the grasp point
/// came nearest to (where there are several) and its closest approach to the named one.
fn verdict_lines(v: &Verdict, scene: &Scene, path: &[[f32; 3]]) -> [String; 2] {
    let word = |ok: bool| if ok { "success" } else { "failure" };
    let went = match scene.objects.len() {
        1 => String::new(),
        _ => format!("went to the {}; ", nearest_object(scene, path)),
    };
    [
        format!(
            "paper's text: {}, authors' code: {}",
            word(v.paper),
            word(v.code)
        ),
        format!(
            "{went}closest to the {}: {:.1} cm",
            scene.objects[scene.target].kind.word(),
            100.0 * v.distances.reach_euclidean
        ),
    ]
}

/// The kind of the object whose centre the executed grasp-point path came closest to.
fn nearest_object(scene: &Scene, path: &[[f32; 3]]) -> &'static str {
    let closest = |o: &[f32; 7]| {
        path.iter()
            .map(|p| (p[0] - o[0]).hypot(p[1] - o[1]).hypot(p[2] - o[2]))
            .fold(f32::INFINITY, f32::min)
    };
    scene
        .objects
        .iter()
        .min_by(|a, b| closest(&a.pose).total_cmp(&closest(&b.pose)))
        .map_or("table", |o| o.kind.word())
}

fn instruction_line(scene: &Scene) -> String {
    let words = mmvae_sim::language::instruction(scene);
    if words.is_empty() {
        format!("task {:?} (no instruction)", scene.task)
    } else {
        format!("\u{201c}{}\u{201d}", words.join(" "))
    }
}

/// The files of one rendered test scene.
pub struct Rendered {
    pub index: usize,
    pub png: PathBuf,
    pub gif: PathBuf,
    pub verdict: Verdict,
    /// What the picture says under the image: the scene and instruction, then the verdicts.
    pub caption: Vec<String>,
}

/// Generate, execute, film and draw test scene `index` of `plan` into `dir`.
pub fn render_episode(
    model: &Model,
    session: &mut Session,
    preset: &Preset,
    plan: &Plan,
    index: usize,
    dir: &Path,
) -> anyhow::Result<Rendered> {
    let scene = mmvae_sim::test_scene(preset, plan.seed, index);
    let inputs = SceneInputs::of(model, &scene);
    let traj = generate_trajectory(model, session, &inputs, plan.scored_draws)?;
    let filming = Filming::default();
    let episode = film(&scene, &traj, plan.steps, &plan.settings(), &filming);
    let o = scene.objects[scene.target].pose;
    let shown = &traj[..traj.len().min(plan.steps)];
    let [verdicts, approach] = verdict_lines(&episode.verdict, &scene, &episode.path);
    let caption = vec![
        format!(
            "{} test scene {index} (seed {}): {}",
            preset,
            plan.seed,
            instruction_line(&scene)
        ),
        verdicts,
        approach,
    ];
    let png = picture(&Scenario {
        image: &inputs.image,
        planned: shown,
        executed: &episode.path,
        target: [o[0], o[1], o[2]],
        caption: caption.clone(),
    })?;
    let name = format!("scene-{index:03}");
    let out = Rendered {
        index,
        png: dir.join(format!("{name}.png")),
        gif: dir.join(format!("{name}.gif")),
        verdict: episode.verdict,
        caption,
    };
    write_png(&out.png, &png)?;
    mmvae_sim::atomic::write_atomic(&out.gif, &animation(&episode, &filming)?)?;
    Ok(out)
}

/// Render test scenes 0..`k` of `plan` into `dir`, on every core.
pub fn render_episodes(
    model: &Model,
    preset: &Preset,
    plan: &Plan,
    k: usize,
    dir: &Path,
    on_scene: impl Fn() + Sync,
) -> anyhow::Result<Vec<Rendered>> {
    std::fs::create_dir_all(dir)?;
    per_scene(model, k, |session, i| {
        let r = render_episode(model, session, preset, plan, i, dir);
        on_scene();
        r
    })
}
