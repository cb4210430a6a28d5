//! Contact sheets: dataset images in a grid, enlarged, each with its trajectory drawn in through
//! the camera model (green while the gripper is open, red while closed).

use image::{imageops, Rgb, RgbImage};

use crate::camera::Camera;
use crate::dataset::Sample;

const OPEN: Rgb<u8> = Rgb([40, 220, 60]);
const CLOSED: Rgb<u8> = Rgb([235, 30, 30]);

/// Draw a line from `a` to `b` (pixel coordinates, row then column), clipped to the image.
fn line(img: &mut RgbImage, a: (f32, f32), b: (f32, f32), colour: Rgb<u8>) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for k in 0..=n {
        let t = k as f32 / n as f32;
        let (r, c) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
        if r >= 0.0 && c >= 0.0 && (r as u32) < img.height() && (c as u32) < img.width() {
            img.put_pixel(c as u32, r as u32, colour);
        }
    }
}

/// One sample's image enlarged `scale` times with its trajectory drawn in.
pub fn annotated(sample: &Sample, image_size: usize, scale: usize) -> RgbImage {
    let small = RgbImage::from_raw(image_size as u32, image_size as u32, sample.image.clone())
        .expect("dataset images are image_size² RGB");
    let side = (image_size * scale) as u32;
    let mut img = imageops::resize(&small, side, side, imageops::FilterType::Nearest);
    let cam = Camera::default();
    let px = |s: &[f32; 4]| cam.project([s[0], s[1], s[2]], image_size * scale);
    for w in sample.trajectory.windows(2) {
        if let (Some(a), Some(b)) = (px(&w[0]), px(&w[1])) {
            line(&mut img, a, b, if w[1][3] > 0.0 { OPEN } else { CLOSED });
        }
    }
    img
}

/// A grid of annotated samples, `cols` wide.
pub fn contact_sheet(samples: &[Sample], image_size: usize, cols: usize, scale: usize) -> RgbImage {
    let cols = cols.max(1);
    let rows = samples.len().div_ceil(cols).max(1);
    let tile = (image_size * scale) as u32;
    let mut sheet = RgbImage::from_pixel(
        cols as u32 * (tile + 2),
        rows as u32 * (tile + 2),
        Rgb([0, 0, 0]),
    );
    for (i, s) in samples.iter().enumerate() {
        let (r, c) = ((i / cols) as i64, (i % cols) as i64);
        imageops::replace(
            &mut sheet,
            &annotated(s, image_size, scale),
            c * (tile as i64 + 2),
            r * (tile as i64 + 2),
        );
    }
    sheet
}
