//! The camera: the target object appears where the camera model projects its centre, the robot
//! is in view, and a freshly built scene renders without a physics step in between.

use mmvae_sim::camera::{save_png, Camera, IMAGE_SIZE};
use mmvae_sim::presets::Preset;
use mmvae_sim::scene::ObjectKind;
use mmvae_sim::settings::SimSettings;
use mmvae_sim::world::{World, WorldOptions};
use rapier3d::math::Vec3;

/// Whether an RGB pixel has the object's base hue (red apple, yellow lemon, blue soap).
fn looks_like(kind: ObjectKind, p: &[u8]) -> bool {
    let (r, g, b) = (p[0] as i32, p[1] as i32, p[2] as i32);
    match kind {
        ObjectKind::Apple => r > 2 * g && r > 2 * b,
        ObjectKind::Lemon => r > 2 * b && g > 2 * b,
        ObjectKind::Soap => b > r + 20,
    }
}

#[test]
fn objects_appear_where_the_camera_projects_them() {
    let cam = Camera::default();
    for name in [
        "reach-2distractors",
        "lift-random",
        "reach-lift-insert-var2",
    ] {
        let preset = Preset::from_name(name).unwrap();
        for i in 0..5 {
            let scene = mmvae_sim::test_scene(&preset, 3, i);
            let img = mmvae_sim::render(&scene);
            assert_eq!(img.len(), IMAGE_SIZE * IMAGE_SIZE * 3);
            if i == 0 {
                let path = std::env::temp_dir().join(format!("mmvae-{name}.png"));
                save_png(&path, &img, IMAGE_SIZE).unwrap();
            }
            for o in &scene.objects {
                let (row, col) = cam
                    .project([o.pose[0], o.pose[1], o.pose[2]], IMAGE_SIZE)
                    .expect("in front of the camera");
                let (r, c) = (row.floor() as usize, col.floor() as usize);
                assert!(
                    r < IMAGE_SIZE && c < IMAGE_SIZE,
                    "{name} {i}: {o:?} at ({row}, {col})"
                );
                let px = &img[(r * IMAGE_SIZE + c) * 3..][..3];
                assert!(
                    looks_like(o.kind, px),
                    "{name} {i}: {:?} at ({r}, {c}) is {px:?}",
                    o.kind
                );
            }
        }
    }
}

#[test]
fn the_robot_fingers_are_in_view() {
    let cam = Camera::default();
    let scene = mmvae_sim::test_scene(&Preset::from_name("reach-random").unwrap(), 1, 0);
    let img = mmvae_sim::render(&scene);
    let world = World::new(&scene, &SimSettings::default(), &WorldOptions::default());
    for f in world.robot.fingers {
        // The finger pad's middle, 2.7 cm below its joint frame along the hand's z (down).
        let t = world.physics.bodies[f]
            .position()
            .transform_point(Vec3::new(0.0, 0.0, 0.027));
        let (row, col) = cam.project(t.to_array(), IMAGE_SIZE).unwrap();
        let px = &img[(row as usize * IMAGE_SIZE + col as usize) * 3..][..3];
        let spread = px.iter().max().unwrap() - px.iter().min().unwrap();
        assert!(
            px[0] < 110 && spread < 20,
            "finger pixel at ({row}, {col}) is {px:?}"
        );
    }
}
