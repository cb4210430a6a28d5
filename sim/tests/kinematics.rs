//! The URDF chain against Franka's published modified-DH table, and IK accuracy.

use mmvae_sim::kinematics::{Chain, IkOptions, ARM_DOF, GRASP_OFFSET, NEUTRAL};
use nalgebra::{Isometry3, Matrix4, Translation3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::FRAC_PI_2;

/// Franka's table (Craig's convention): a, d, alpha per joint, then the flange (d = 0.107).
const DH: [(f64, f64, f64); 8] = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -FRAC_PI_2),
    (0.0, 0.316, FRAC_PI_2),
    (0.0825, 0.0, FRAC_PI_2),
    (-0.0825, 0.384, -FRAC_PI_2),
    (0.0, 0.0, FRAC_PI_2),
    (0.088, 0.0, FRAC_PI_2),
    (0.0, 0.107, 0.0),
];

/// Flange pose from the DH table: T = RotX(alpha) TransX(a) RotZ(theta) TransZ(d).
fn dh_flange(q: &[f64; ARM_DOF]) -> Matrix4<f64> {
    let mut t = Matrix4::identity();
    for (i, &(a, d, alpha)) in DH.iter().enumerate() {
        let theta = q.get(i).copied().unwrap_or(0.0);
        let (ca, sa, ct, st) = (alpha.cos(), alpha.sin(), theta.cos(), theta.sin());
        #[rustfmt::skip]
        let m = Matrix4::new(
            ct, -st, 0.0, a,
            st * ca, ct * ca, -sa, -d * sa,
            st * sa, ct * sa, ca, d * ca,
            0.0, 0.0, 0.0, 1.0,
        );
        t *= m;
    }
    t
}

#[test]
fn urdf_forward_kinematics_matches_franka_dh() {
    let chain = Chain::panda();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut configs = vec![[0.0; ARM_DOF], NEUTRAL];
    for _ in 0..8 {
        configs.push(std::array::from_fn(|i| {
            rng.random_range(chain.joints[i].lower..chain.joints[i].upper)
        }));
    }
    let mut worst: f64 = 0.0;
    for q in &configs {
        let flange = dh_flange(q);
        // The grasp point lies GRASP_OFFSET along the flange's z axis.
        let want = flange * nalgebra::Vector4::new(0.0, 0.0, GRASP_OFFSET, 1.0);
        let got = chain.forward(q).translation.vector;
        let err = (got - want.xyz()).norm();
        worst = worst.max(err);
        assert!(err < 1e-3, "q {q:?}: URDF {got:?} vs DH {want:?}, {err} m");
        // Orientation too: the flange z axis must agree.
        let z_dh = flange.fixed_view::<3, 1>(0, 2).into_owned();
        let z = chain.forward(q).rotation * nalgebra::Vector3::z();
        assert!(
            (z - z_dh).norm() < 1e-6,
            "q {q:?}: z axis {z:?} vs {z_dh:?}"
        );
    }
}

#[test]
fn neutral_pose_points_the_gripper_down() {
    let z = Chain::panda().down_rotation() * nalgebra::Vector3::z();
    assert!(
        (z + nalgebra::Vector3::z()).norm() < 0.02,
        "hand z axis {z:?}"
    );
}

#[test]
fn ik_reaches_random_reachable_targets_within_5mm() {
    let chain = Chain::panda();
    let down = chain.down_rotation();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut worst: f64 = 0.0;
    for _ in 0..20 {
        // Table-top workspace relative to the base at (-0.6, 0, 0) (spec §4).
        let p = Translation3::new(
            rng.random_range(0.45..0.85),
            rng.random_range(-0.3..0.3),
            rng.random_range(0.02..0.35),
        );
        let target = Isometry3::from_parts(p, down);
        let sol = chain.inverse(&target, &NEUTRAL, &IkOptions::default());
        worst = worst.max(sol.position_error);
        assert!(
            sol.position_error < 5e-3 && sol.rotation_error < 0.02,
            "target {p:?}: {sol:?}"
        );
        let got = chain.forward(&sol.q).translation.vector;
        assert!((got - p.vector).norm() < 5e-3);
    }
    eprintln!("IK worst position error over 20 targets: {worst:e} m");
}
