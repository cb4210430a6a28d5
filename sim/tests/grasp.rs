//! The fingers move, and a friction grasp holds each object through a 0.2 m lift, with either
//! arm drive.

use mmvae_sim::scene::{ObjectKind, Placement, Scene, Task};
use mmvae_sim::settings::{ArmDrive, SimSettings};
use mmvae_sim::world::{World, WorldOptions, SETTLE_STEPS};

fn one_object(kind: ObjectKind, x: f32, y: f32) -> Scene {
    Scene {
        seed: 0,
        task: Task::Lift,
        objects: vec![Placement {
            kind,
            pose: [x, y, 0.05, 0.0, 0.0, 0.0, 1.0],
        }],
        target: 0,
        drawer: None,
        robot_base: [-0.6, 0.0, 0.0],
    }
}

fn go(w: &mut World, t: [f32; 4], steps: usize) -> [f32; 3] {
    let mut e = w.ee();
    for _ in 0..steps {
        e = w.control_step(t);
    }
    e
}

#[test]
fn fingers_close_and_a_grasp_survives_a_lift() {
    check_grasps(ArmDrive::Motors);
}

#[test]
fn fingers_close_and_a_grasp_survives_a_lift_with_the_kinematic_arm() {
    check_grasps(ArmDrive::Kinematic);
}

fn check_grasps(arm: ArmDrive) {
    let settings = SimSettings {
        arm,
        ..SimSettings::default()
    };
    for kind in [ObjectKind::Soap, ObjectKind::Apple, ObjectKind::Lemon] {
        let mut w = World::new(
            &one_object(kind, 0.12, 0.05),
            &settings,
            &WorldOptions::default(),
        );
        for _ in 0..SETTLE_STEPS {
            w.step_physics();
        }
        let o = w.object_pose(0);
        go(&mut w, [o[0], o[1], 0.2, 1.0], 15);
        let at = go(&mut w, [o[0], o[1], o[2], 1.0], 15);
        let f = w.finger_openings();
        assert!(
            f[0] > 0.039 && f[1] > 0.039,
            "{kind:?}: fingers not open: {f:?}"
        );
        go(&mut w, [o[0], o[1], o[2], -1.0], 6);
        let f = w.finger_openings();
        assert!(
            f[0] < 0.035 && f[1] < 0.035,
            "{kind:?}: fingers did not close: {f:?}"
        );
        go(&mut w, [o[0], o[1], o[2] + 0.2, -1.0], 12);
        let up = w.ee();
        let lifted = w.object_pose(0);
        // Slip: how far the object fell behind the hand during the lift.
        let slip = (up[2] - at[2]) - (lifted[2] - o[2]);
        eprintln!(
            "{kind:?}: lifted {:.4} m, slip {slip:.5} m",
            lifted[2] - o[2]
        );
        assert!(
            lifted[2] - o[2] > 0.19,
            "{kind:?}: object at {lifted:?}, ee {up:?}"
        );
        assert!(slip < 0.003, "{kind:?}: slipped {slip} m");
    }
}
