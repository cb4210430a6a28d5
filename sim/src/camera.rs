//! The static top-view camera at the LANRO pose (spec §4), drawn by casting rays into Rapier's
//! query pipeline: per-material colours, simple procedural textures, Lambert shading from the
//! surface normal; rendered at `render_size` and area-resized to the dataset's image size.

use image::{imageops, ImageBuffer, Rgb, RgbImage};
use rapier3d::prelude::*;

use crate::world::{Material, World};

/// Output side (64) of dataset images.
pub const IMAGE_SIZE: usize = 64;

/// A pinhole camera looking at `target` from `eye`, world z up.
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    pub eye: [f32; 3],
    pub target: [f32; 3],
    /// Vertical field of view, degrees.
    pub fov_deg: f32,
}

impl Default for Camera {
    /// LANRO's: distance 0.5 m, pitch -60 deg, facing the robot, looking at (0.1, 0, 0).
    fn default() -> Self {
        let (d, pitch) = (0.5f32, 60f32.to_radians());
        Self {
            eye: [0.1 + d * pitch.cos(), 0.0, d * pitch.sin()],
            target: [0.1, 0.0, 0.0],
            fov_deg: 60.0,
        }
    }
}

impl Camera {
    /// Forward, right and up unit vectors.
    fn basis(&self) -> (Vector, Vector, Vector) {
        let f = (Vector::from(self.target) - Vector::from(self.eye)).normalize();
        let r = f.cross(Vector::Z).normalize();
        (f, r, r.cross(f))
    }

    /// Ray through pixel centre (row, col) of a `size` x `size` image.
    fn ray(&self, row: usize, col: usize, size: usize) -> Ray {
        let (f, r, u) = self.basis();
        let t = (self.fov_deg.to_radians() / 2.0).tan();
        let x = (2.0 * (col as f32 + 0.5) / size as f32 - 1.0) * t;
        let y = (1.0 - 2.0 * (row as f32 + 0.5) / size as f32) * t;
        Ray::new(Vector::from(self.eye), (f + r * x + u * y).normalize())
    }

    /// Where a world point lands in a `size` x `size` image: (row, col), fractional pixels.
    pub fn project(&self, p: [f32; 3], size: usize) -> Option<(f32, f32)> {
        let (f, r, u) = self.basis();
        let d = Vector::from(p) - Vector::from(self.eye);
        let z = d.dot(f);
        if z <= 0.0 {
            return None;
        }
        let t = (self.fov_deg.to_radians() / 2.0).tan();
        let (x, y) = (d.dot(r) / z / t, d.dot(u) / z / t);
        Some(((1.0 - y) * size as f32 / 2.0, (x + 1.0) * size as f32 / 2.0))
    }
}

/// A small integer hash of a lattice cell, for speckle textures.
fn hash3(x: i32, y: i32, z: i32) -> u32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ (z as u32).wrapping_mul(0xcb1a_b31f);
    h ^= h >> 13;
    h.wrapping_mul(0x5bd1_e995) >> 24
}

/// Base colour (linear 0..1) of a material at a point in the body's own frame.
fn albedo(m: Material, local: Vector) -> [f32; 3] {
    let cell = |s: f32| {
        hash3(
            (local.x / s).floor() as i32,
            (local.y / s).floor() as i32,
            (local.z / s).floor() as i32,
        )
    };
    match m {
        // Light wood with broad stripes along x.
        Material::Table => {
            let stripe = ((local.y * 40.0).sin() * 0.5 + 0.5) * 0.08;
            [0.72 - stripe, 0.62 - stripe, 0.48 - stripe]
        }
        Material::Robot => [0.88, 0.88, 0.9],
        Material::Finger => [0.25, 0.25, 0.28],
        // Red with yellow speckles.
        Material::Apple => {
            if cell(0.008) > 225 {
                [0.95, 0.8, 0.2]
            } else {
                [0.8, 0.08, 0.06]
            }
        }
        // Yellow with darker dimples.
        Material::Lemon => {
            let k = if cell(0.006) > 200 { 0.8 } else { 1.0 };
            [0.98 * k, 0.88 * k, 0.12 * k]
        }
        // Light blue with white bands across its length.
        Material::Soap => {
            if (local.x * 60.0).sin() > 0.6 {
                [0.78, 0.9, 1.0]
            } else {
                [0.35, 0.6, 0.95]
            }
        }
        Material::Cabinet => [0.45, 0.3, 0.18],
        Material::Drawer => [0.6, 0.42, 0.25],
    }
}

/// Light direction (toward the light) and the ambient share.
const LIGHT: [f32; 3] = [0.3, 0.2, 1.0];
const AMBIENT: f32 = 0.35;
const BACKGROUND: [u8; 3] = [40, 40, 48];

/// Render `world` at `size` x `size` (HWC RGB). Call [`World::update_queries`] (or step) after
/// building or teleporting anything: the ray casts see the last pipeline update.
pub fn render_raw(world: &World, camera: &Camera, size: usize) -> RgbImage {
    let light = Vector::from(LIGHT).normalize();
    let query = world.physics.query_pipeline();
    ImageBuffer::from_fn(size as u32, size as u32, |col, row| {
        let ray = camera.ray(row as usize, col as usize, size);
        let Some((h, hit)) = query.cast_ray_and_get_normal(&ray, 5.0, true) else {
            return Rgb(BACKGROUND);
        };
        let collider = &world.physics.colliders[h];
        let m = Material::from_user_data(collider.user_data);
        let p = ray.point_at(hit.time_of_impact);
        let local = collider
            .parent()
            .map(|b| {
                world.physics.bodies[b]
                    .position()
                    .inverse_transform_point(p)
            })
            .unwrap_or(p);
        let shade = AMBIENT + (1.0 - AMBIENT) * hit.normal.dot(light).max(0.0);
        Rgb(albedo(m, local).map(|c| (c * shade * 255.0).round().clamp(0.0, 255.0) as u8))
    })
}

/// The dataset image of `world`: rendered at `render_size`, resized to IMAGE_SIZE, HWC bytes.
pub fn render_world(world: &World, render_size: usize) -> Vec<u8> {
    let raw = render_raw(world, &Camera::default(), render_size);
    let small = if render_size == IMAGE_SIZE {
        raw
    } else {
        imageops::resize(
            &raw,
            IMAGE_SIZE as u32,
            IMAGE_SIZE as u32,
            imageops::FilterType::Triangle,
        )
    };
    small.into_raw()
}

/// Save HWC RGB bytes of a square image as PNG.
pub fn save_png(path: &std::path::Path, rgb: &[u8], size: usize) -> Result<(), image::ImageError> {
    let img = RgbImage::from_raw(size as u32, size as u32, rgb.to_vec()).ok_or_else(|| {
        image::ImageError::Parameter(image::error::ParameterError::from_kind(
            image::error::ParameterErrorKind::DimensionMismatch,
        ))
    })?;
    img.save(path)
}
