//! Episode pictures: the paths land where the camera model projects them, the caption is
//! written, and `mmvae eval --render K` writes a valid PNG and a many-frame GIF per scene whose
//! verdict is the evaluation's.

use std::process::Command;

use image::{AnimationDecoder, Rgb, RgbImage};
use mmvae_lab::eval::{evaluate, Plan};
use mmvae_lab::pictures::{
    picture, render_episodes, Scenario, EXECUTED, PLANNED_CLOSED, PLANNED_OPEN, SCALE, TARGET,
};
use mmvae_runtime::Model;
use mmvae_sim::camera::{Camera, IMAGE_SIZE};
use mmvae_sim::presets::Preset;
use mmvae_sim::settings::ArmDrive;

const SIDE: usize = IMAGE_SIZE * SCALE;

fn at(img: &RgbImage, p: [f32; 3]) -> Rgb<u8> {
    let (row, col) = Camera::default().project(p, SIDE).unwrap();
    *img.get_pixel(col as u32, row as u32)
}

fn scenario(caption: &[&str]) -> RgbImage {
    let grey = vec![90u8; IMAGE_SIZE * IMAGE_SIZE * 3];
    // Across the table 10 cm up, open, closing on the last leg; the arm ran nearer the robot.
    let planned = [
        [0.15, -0.10, 0.10, 1.0],
        [0.15, 0.0, 0.10, 1.0],
        [0.15, 0.10, 0.10, -1.0],
    ];
    // It starts beside the lens, thousands of pixels off the image.
    let executed = [[0.34, 0.3, 0.42], [0.25, -0.10, 0.02], [0.25, 0.10, 0.02]];
    picture(&Scenario {
        image: &grey,
        planned: &planned,
        executed: &executed,
        target: [0.0, 0.0, 0.02],
        caption: caption.iter().map(|s| s.to_string()).collect(),
    })
    .unwrap()
}

fn rgb(c: plotters::style::RGBColor) -> Rgb<u8> {
    Rgb([c.0, c.1, c.2])
}

#[test]
fn paths_land_where_the_camera_projects_them() {
    let img = scenario(&["\u{201c}reach\u{201d}", "success"]);
    assert_eq!(img.width() as usize, SIDE);
    assert!(img.height() as usize > SIDE, "a text band under the image");
    assert_eq!(at(&img, [0.15, -0.10, 0.10]), rgb(PLANNED_OPEN));
    // Points along the legs (lines across the table at one x and z stay on one image row).
    assert_eq!(at(&img, [0.15, 0.05, 0.10]), rgb(PLANNED_CLOSED));
    assert_eq!(at(&img, [0.25, 0.0, 0.02]), rgb(EXECUTED));
    // The named object is ringed, not covered: its centre keeps the camera image's grey.
    assert_eq!(at(&img, [0.0, 0.0, 0.02]), Rgb([90; 3]));
    let (row, col) = Camera::default().project([0.0, 0.0, 0.02], SIDE).unwrap();
    let ring =
        (row as u32 - 24..row as u32 - 19).any(|r| *img.get_pixel(col as u32, r) == rgb(TARGET));
    assert!(ring, "no ring above the named object");
}

#[test]
fn the_caption_is_written_under_the_image() {
    let with = scenario(&["\u{201c}move left the soap\u{201d}", "failure"]);
    let without = scenario(&[]);
    let band_ink = |img: &RgbImage| {
        (SIDE as u32 + 4..SIDE as u32 + 50)
            .flat_map(|y| (0..img.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 != [255; 3])
            .count()
    };
    assert!(band_ink(&with) > 200, "{}", band_ink(&with));
    assert_eq!(band_ink(&without), 0);
}

fn shipped_model() -> Model {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/reach-fixed.safetensors"
    );
    Model::from_path(std::path::Path::new(path)).unwrap()
}

#[test]
fn rendered_episodes_are_valid_files_with_the_evaluations_verdicts() {
    let model = shipped_model();
    let preset = Preset::from_name("reach-fixed").unwrap();
    let plan = Plan {
        trials: 2,
        seed: 4,
        steps: 12,
        arm: ArmDrive::Kinematic,
        scored_draws: 0,
    };
    let dir = tempfile::tempdir().unwrap();
    let rendered = render_episodes(&model, &preset, &plan, 2, dir.path(), || {}).unwrap();
    let report = evaluate(&model, &preset, &plan, || {}).unwrap();
    for (r, t) in rendered.iter().zip(&report.per_trial) {
        assert_eq!((r.index, r.verdict), (t.index, t.verdict));
        let png = image::open(&r.png).unwrap();
        assert_eq!(png.width() as usize, SIDE);
        let gif = std::fs::File::open(&r.gif).unwrap();
        let decoder = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(gif)).unwrap();
        let frames = decoder.into_frames().collect_frames().unwrap();
        // The start and a frame every 2 of the 12 steps.
        assert_eq!(frames.len(), 7);
        assert_ne!(frames[0].buffer(), frames[6].buffer());
    }
}

#[test]
fn eval_render_writes_the_pictures_and_refuses_more_than_its_trials() {
    let model = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/reach-fixed.safetensors"
    );
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let eval = |trials: &str, render: &str| {
        Command::new(env!("CARGO_BIN_EXE_mmvae"))
            .args(["eval", model, "--preset", "reach-fixed", "--steps", "6"])
            .args(["--arm", "kinematic", "--trials", trials, "--render", render])
            .args(["--out", out])
            .output()
            .unwrap()
    };
    let bad = eval("1", "2");
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("--render 2") && err.contains("--trials 1"),
        "{err}"
    );
    let ok = eval("2", "1");
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let episodes = dir.path().join("episodes");
    assert!(episodes.join("scene-000.png").exists());
    assert!(episodes.join("scene-000.gif").exists());
    assert!(!episodes.join("scene-001.png").exists());
    // Not a terminal: the log has the job's closing line and no bar.
    let err = String::from_utf8_lossy(&ok.stderr);
    assert!(err.contains("eval reach-fixed: "), "{err}");
    assert!(!err.contains('\r'), "{err}");
}
