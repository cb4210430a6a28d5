//! The Panda's kinematic chain read from the URDF: forward kinematics and damped-least-squares IK.
//!
//! Works in f64 in the robot base frame. The tracked point is the grasp point
//! [`GRASP_OFFSET`] beyond the flange (`panda_link8`), as in LANRO (spec §4).

use nalgebra::{Isometry3, Matrix6, SMatrix, Translation3, Unit, UnitQuaternion, Vector3, Vector6};

/// Geometric Jacobian: 6 rows (linear, angular) by the arm joints.
type Jac = SMatrix<f64, 6, ARM_DOF>;

/// The Panda description kept in the repository.
pub const PANDA_URDF: &str = include_str!("../urdf/panda.urdf");
/// Arm joints (the fingers are driven separately).
pub const ARM_DOF: usize = 7;
/// Grasp point beyond the hand flange along the flange's z axis, metres (spec §4).
pub const GRASP_OFFSET: f64 = 0.105;
/// Neutral arm pose (spec §4).
pub const NEUTRAL: [f64; ARM_DOF] = [0.0, 0.41, 0.0, -1.85, 0.0, 2.26, 0.79];

#[derive(Debug, thiserror::Error)]
pub enum KinematicsError {
    #[error("URDF: {0}")]
    Parse(String),
    #[error("URDF: no joint has parent link `{0}`")]
    MissingJoint(String),
    #[error("URDF: joint `{name}` is {found}, expected {expected}")]
    JointType {
        name: String,
        found: String,
        expected: &'static str,
    },
}

/// One revolute arm joint: its origin in the parent link frame, its axis and limits.
#[derive(Debug, Clone)]
pub struct ArmJoint {
    pub name: String,
    pub origin: Isometry3<f64>,
    pub axis: Unit<Vector3<f64>>,
    pub lower: f64,
    pub upper: f64,
}

/// A prismatic finger joint: origin in the hand frame, axis, travel.
#[derive(Debug, Clone)]
pub struct FingerJoint {
    /// The finger's link name.
    pub link: String,
    pub origin: Isometry3<f64>,
    pub axis: Unit<Vector3<f64>>,
    pub upper: f64,
}

/// The chain from `panda_link0` to the grasp point, plus the hand's finger joints.
#[derive(Debug, Clone)]
pub struct Chain {
    /// Link names, `panda_link0` ..= `panda_link7` (ARM_DOF + 1).
    pub links: Vec<String>,
    pub joints: Vec<ArmJoint>,
    /// `panda_link7` -> `panda_hand` (the flange joint and the hand's yaw).
    pub hand: Isometry3<f64>,
    /// The two fingers, left then right, in the hand frame.
    pub fingers: [FingerJoint; 2],
    pub robot: urdf_rs::Robot,
}

/// A URDF origin (xyz + roll-pitch-yaw) as an isometry.
pub fn origin_iso(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

fn axis_of(j: &urdf_rs::Joint) -> Unit<Vector3<f64>> {
    let [x, y, z] = j.axis.xyz.0;
    Unit::new_normalize(Vector3::new(x, y, z))
}

impl Chain {
    /// The chain of the repository's Panda, parsed once per process.
    pub fn panda() -> &'static Self {
        static PANDA: std::sync::OnceLock<Chain> = std::sync::OnceLock::new();
        PANDA.get_or_init(|| Self::from_urdf(PANDA_URDF).expect("the bundled URDF is valid"))
    }

    /// Read a Panda-like URDF: 7 revolute joints from `panda_link0`, fixed joints to `panda_hand`,
    /// two prismatic fingers.
    pub fn from_urdf(text: &str) -> Result<Self, KinematicsError> {
        let robot =
            urdf_rs::read_from_string(text).map_err(|e| KinematicsError::Parse(e.to_string()))?;
        let child_of = |parent: &str| {
            robot
                .joints
                .iter()
                .find(|j| j.parent.link == parent)
                .ok_or_else(|| KinematicsError::MissingJoint(parent.to_string()))
        };
        let expect = |j: &urdf_rs::Joint, want: urdf_rs::JointType, name: &'static str| {
            if j.joint_type == want {
                Ok(())
            } else {
                Err(KinematicsError::JointType {
                    name: j.name.clone(),
                    found: format!("{:?}", j.joint_type),
                    expected: name,
                })
            }
        };
        let mut links = vec!["panda_link0".to_string()];
        let mut joints = Vec::with_capacity(ARM_DOF);
        for _ in 0..ARM_DOF {
            let j = child_of(links.last().expect("non-empty"))?;
            expect(j, urdf_rs::JointType::Revolute, "revolute")?;
            joints.push(ArmJoint {
                name: j.name.clone(),
                origin: origin_iso(&j.origin),
                axis: axis_of(j),
                lower: j.limit.lower,
                upper: j.limit.upper,
            });
            links.push(j.child.link.clone());
        }
        // Fold the fixed joints between the last arm link and the hand.
        let mut hand = Isometry3::identity();
        let mut at = links.last().expect("non-empty").clone();
        while at != "panda_hand" {
            let j = child_of(&at)?;
            expect(j, urdf_rs::JointType::Fixed, "fixed")?;
            hand *= origin_iso(&j.origin);
            at = j.child.link.clone();
        }
        let fingers: Vec<FingerJoint> = robot
            .joints
            .iter()
            .filter(|j| j.parent.link == "panda_hand")
            .map(|j| {
                expect(j, urdf_rs::JointType::Prismatic, "prismatic")?;
                Ok(FingerJoint {
                    link: j.child.link.clone(),
                    origin: origin_iso(&j.origin),
                    axis: axis_of(j),
                    upper: j.limit.upper,
                })
            })
            .collect::<Result<_, KinematicsError>>()?;
        let fingers: [FingerJoint; 2] = fingers
            .try_into()
            .map_err(|_| KinematicsError::MissingJoint("panda_hand (two fingers)".into()))?;
        Ok(Self {
            links,
            joints,
            hand,
            fingers,
            robot,
        })
    }

    /// Poses of `panda_link0..=panda_link7` in the base frame.
    pub fn link_poses(&self, q: &[f64; ARM_DOF]) -> [Isometry3<f64>; ARM_DOF + 1] {
        let mut out = [Isometry3::identity(); ARM_DOF + 1];
        for (i, j) in self.joints.iter().enumerate() {
            let rot = UnitQuaternion::from_axis_angle(&j.axis, q[i]);
            out[i + 1] = out[i] * j.origin * rot;
        }
        out
    }

    /// `panda_link7` -> grasp point (the hand's frame, moved along the flange's z).
    pub fn grasp_from_link7(&self) -> Isometry3<f64> {
        self.hand * Translation3::new(0.0, 0.0, GRASP_OFFSET)
    }

    /// Pose of the grasp point in the base frame.
    pub fn forward(&self, q: &[f64; ARM_DOF]) -> Isometry3<f64> {
        self.link_poses(q)[ARM_DOF] * self.grasp_from_link7()
    }

    /// Geometric Jacobian (linear rows first) of the grasp point, and the grasp pose.
    fn jacobian(&self, q: &[f64; ARM_DOF]) -> (Jac, Isometry3<f64>) {
        let poses = self.link_poses(q);
        let tip = poses[ARM_DOF] * self.grasp_from_link7();
        let p = tip.translation.vector;
        let mut jac = Jac::zeros();
        for i in 0..ARM_DOF {
            let frame = poses[i + 1];
            let axis = frame.rotation * self.joints[i].axis.into_inner();
            let lin = axis.cross(&(p - frame.translation.vector));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&axis);
        }
        (jac, tip)
    }

    /// Clamp `q` into the joint limits.
    pub fn clamp(&self, q: &mut [f64; ARM_DOF]) {
        for (v, j) in q.iter_mut().zip(&self.joints) {
            *v = v.clamp(j.lower, j.upper);
        }
    }
}

/// Options of [`Chain::inverse`]; defaults in the field docs.
#[derive(Debug, Clone, Copy)]
pub struct IkOptions {
    /// Damping of the least squares (0.02).
    pub damping: f64,
    /// Iterations at most (100).
    pub max_iters: usize,
    /// Stop when the position error is below this and the rotation error below 10x it (1e-5).
    pub tolerance: f64,
    /// Largest joint change per iteration, rad (0.2).
    pub max_step: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            damping: 0.02,
            max_iters: 100,
            tolerance: 1e-5,
            max_step: 0.2,
        }
    }
}

/// An IK solution and how far it is from the target.
#[derive(Debug, Clone, Copy)]
pub struct IkSolution {
    pub q: [f64; ARM_DOF],
    /// Remaining position error, metres.
    pub position_error: f64,
    /// Remaining rotation error, radians (approximately).
    pub rotation_error: f64,
}

/// 6D error from `at` to `target`: position, then the rotation as a scaled axis.
fn pose_error(at: &Isometry3<f64>, target: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - at.translation.vector;
    let dr = (target.rotation * at.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

impl Chain {
    /// Damped least squares from `seed` toward the grasp pose `target` (base frame), within limits.
    pub fn inverse(
        &self,
        target: &Isometry3<f64>,
        seed: &[f64; ARM_DOF],
        opts: &IkOptions,
    ) -> IkSolution {
        let mut q = *seed;
        self.clamp(&mut q);
        let lambda2 = opts.damping * opts.damping;
        for _ in 0..opts.max_iters {
            let (jac, tip) = self.jacobian(&q);
            let err = pose_error(&tip, target);
            if err.fixed_rows::<3>(0).norm() < opts.tolerance
                && err.fixed_rows::<3>(3).norm() < 10.0 * opts.tolerance
            {
                break;
            }
            let jjt = jac * jac.transpose() + Matrix6::identity() * lambda2;
            let Some(inv) = jjt.try_inverse() else { break };
            let dq = jac.transpose() * (inv * err);
            let scale = (opts.max_step / dq.amax()).min(1.0);
            for (v, d) in q.iter_mut().zip(dq.iter()) {
                *v += d * scale;
            }
            self.clamp(&mut q);
        }
        let err = pose_error(&self.forward(&q), target);
        IkSolution {
            q,
            position_error: err.fixed_rows::<3>(0).norm(),
            rotation_error: err.fixed_rows::<3>(3).norm(),
        }
    }

    /// The grasp orientation used everywhere: pointing straight down, the neutral pose's yaw.
    pub fn down_rotation(&self) -> UnitQuaternion<f64> {
        self.forward(&NEUTRAL).rotation
    }
}
