//! The Rapier world of one scene, built by one small function per mechanism (table, panda,
//! object, cabinet), and its 25 Hz control step.
//!
//! The arm (from the URDF) is driven one of two ways (`SimSettings::arm`): by default it is a
//! Rapier multibody whose joint position motors track the interpolated IK joint targets; or its
//! links are kinematic bodies posed every physics step by forward kinematics of those targets
//! (an ideal joint servo; docs/sim.md). The fingers are dynamic bodies on prismatic impulse
//! joints driven by force-based position motors, so grasps hold by friction only.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;

use crate::kinematics::{origin_iso, ArmJoint, Chain, IkOptions, ARM_DOF, NEUTRAL};
use crate::scene::{ObjectKind, Scene};
use crate::settings::{ArmDrive, SimSettings};

/// What a collider is, for the camera's colours (stored in `Collider::user_data`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Material {
    Table = 0,
    Robot = 1,
    Finger = 2,
    Apple = 3,
    Lemon = 4,
    Soap = 5,
    Cabinet = 6,
    Drawer = 7,
}

impl Material {
    pub fn from_user_data(d: u128) -> Self {
        match d {
            1 => Material::Robot,
            2 => Material::Finger,
            3 => Material::Apple,
            4 => Material::Lemon,
            5 => Material::Soap,
            6 => Material::Cabinet,
            7 => Material::Drawer,
            _ => Material::Table,
        }
    }
    fn of(kind: ObjectKind) -> Self {
        match kind {
            ObjectKind::Apple => Material::Apple,
            ObjectKind::Lemon => Material::Lemon,
            ObjectKind::Soap => Material::Soap,
        }
    }
}

// Collision groups: the arm touches only objects and the cabinet (never the table or itself).
const G_ARM: Group = Group::GROUP_1;
const G_FINGER: Group = Group::GROUP_2;
const G_OBJECT: Group = Group::GROUP_3;
const G_TABLE: Group = Group::GROUP_4;
const G_CABINET: Group = Group::GROUP_5;
const G_DRAWER: Group = Group::GROUP_6;

pub(crate) fn groups(member: Group, filter: Group) -> InteractionGroups {
    InteractionGroups::new(member, filter, InteractionTestMode::And)
}

/// Gains of the arm's joint motors (`ArmDrive::Motors`), measured to track within 5 mm with
/// grasps that hold (docs/sim.md): softness 1/(dt^2 k + dt c) = 0.003 and position correction
/// k / (dt k + c) = 190 /s at 500 Hz. Stiffer motors made held objects burst out of the fingers;
/// softer ones lag. The links are weightless (the Panda's controller compensates gravity) and
/// the torque uncapped (at the URDF efforts the expert's 1 m/s steps lagged 8 cm).
const MOTOR_STIFFNESS: f32 = 3e7;
/// The damping paired with [`MOTOR_STIFFNESS`].
const MOTOR_DAMPING: f32 = 1e5;

/// Physical constants of the world; defaults in the field docs.
#[derive(Debug, Clone, Copy)]
pub struct WorldOptions {
    /// Grip force of each finger when closed on an object, N (20).
    pub grip_force: f32,
    /// Table friction (0.2, spec §4); objects and fingers use 1.0.
    pub table_friction: f32,
    /// Mass added to each finger, kg (0.1): light fingers between a heavy object and the
    /// arm let the solver converge badly and the object creep down.
    pub finger_extra_mass: f32,
}

impl Default for WorldOptions {
    fn default() -> Self {
        Self {
            grip_force: 20.0,
            table_friction: 0.2,
            finger_extra_mass: 0.1,
        }
    }
}

/// Height objects are dropped from (centre z, spec §4).
pub const DROP_Z: f32 = 0.05;
/// Physics steps an object is left to settle after being dropped.
pub const SETTLE_STEPS: usize = 100;
/// Half-width the finger spring is tuned for: the grip equals `grip_force` there.
const GRIP_HALF_WIDTH: f32 = 0.025;

fn pose_f32(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
    )
}

fn pose_f64(p: &Pose) -> Isometry3<f64> {
    let (t, r) = (p.translation, p.rotation);
    Isometry3::from_parts(
        Translation3::new(t.x as f64, t.y as f64, t.z as f64),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            r.w as f64, r.x as f64, r.y as f64, r.z as f64,
        )),
    )
}

/// Rotation taking the joint frame's x axis (Rapier's joint axis) onto `axis`.
fn x_onto(axis: &Vector3<f64>) -> Isometry3<f64> {
    let rot = UnitQuaternion::rotation_between(&Vector3::x(), axis).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
    });
    Isometry3::from_parts(Translation3::identity(), rot)
}

/// Handles of the robot's parts.
#[derive(Debug, Clone)]
pub struct RobotHandles {
    /// `panda_link0..=panda_link7`; link 7 also carries the hand's colliders.
    pub links: [RigidBodyHandle; ARM_DOF + 1],
    /// The multibody joints of the arm under `ArmDrive::Motors`: joint `i` moves `links[i + 1]`.
    pub arm_joints: Option<[MultibodyJointHandle; ARM_DOF]>,
    pub fingers: [RigidBodyHandle; 2],
    pub finger_joints: [ImpulseJointHandle; 2],
}

/// Handles of the cabinet: its fixed body and the drawer on its prismatic joint.
#[derive(Debug, Clone, Copy)]
pub struct CabinetHandles {
    pub cabinet: RigidBodyHandle,
    pub drawer: RigidBodyHandle,
    pub joint: ImpulseJointHandle,
}

/// The table: a fixed box whose top is z = 0, 1.8 x 1.8 m (spec §4).
pub fn table(physics: &mut PhysicsWorld, friction: f32) -> RigidBodyHandle {
    let body = RigidBodyBuilder::fixed().translation(Vector::new(-0.1, 0.0, -0.02));
    let collider = ColliderBuilder::cuboid(0.9, 0.9, 0.02)
        .friction(friction)
        .collision_groups(groups(G_TABLE, G_OBJECT | G_FINGER | G_CABINET))
        .user_data(Material::Table as u128);
    physics.insert(body, collider).0
}

/// A URDF collision element as a Rapier collider builder (primitives only).
fn urdf_collider(c: &urdf_rs::Collision) -> Option<ColliderBuilder> {
    let b = match &c.geometry {
        urdf_rs::Geometry::Box { size } => ColliderBuilder::cuboid(
            size.0[0] as f32 / 2.0,
            size.0[1] as f32 / 2.0,
            size.0[2] as f32 / 2.0,
        ),
        urdf_rs::Geometry::Capsule { radius, length } => {
            ColliderBuilder::capsule_z(*length as f32 / 2.0, *radius as f32)
        }
        // URDF cylinders run along z, Rapier's along y.
        urdf_rs::Geometry::Cylinder { radius, length } => {
            ColliderBuilder::cylinder(*length as f32 / 2.0, *radius as f32).position(
                Pose::from_rotation(Rotation::from_rotation_x(std::f32::consts::FRAC_PI_2)),
            )
        }
        urdf_rs::Geometry::Sphere { radius } => ColliderBuilder::ball(*radius as f32),
        urdf_rs::Geometry::Mesh { .. } => return None,
    };
    Some(b)
}

/// Attach a URDF link's collision shapes to `body`, placed by `offset` (link -> body frame).
fn attach_link(
    physics: &mut PhysicsWorld,
    body: RigidBodyHandle,
    link: &urdf_rs::Link,
    offset: &Isometry3<f64>,
    look: (Material, InteractionGroups),
) {
    let n = link.collision.len().max(1) as f32;
    for c in &link.collision {
        let Some(builder) = urdf_collider(c) else {
            continue;
        };
        let local = offset * origin_iso(&c.origin) * pose_f64(&builder.position);
        let collider = builder
            .position(pose_f32(&local))
            .mass(link.inertial.mass.value as f32 / n)
            .friction(1.0)
            .collision_groups(look.1)
            .user_data(look.0 as u128);
        physics
            .colliders
            .insert_with_parent(collider, body, &mut physics.bodies);
    }
}

fn urdf_link<'a>(chain: &'a Chain, name: &str) -> &'a urdf_rs::Link {
    chain
        .robot
        .links
        .iter()
        .find(|l| l.name == name)
        .expect("the chain was read from this robot")
}

/// The Panda at `base` in joint configuration `q`, driven by `arm`, fingers open.
pub fn panda(
    physics: &mut PhysicsWorld,
    chain: &Chain,
    base: &Isometry3<f64>,
    q: &[f64; ARM_DOF],
    arm: ArmDrive,
    opts: &WorldOptions,
) -> RobotHandles {
    let poses = chain.link_poses(q);
    let arm_look = (
        Material::Robot,
        groups(G_ARM, G_OBJECT | G_CABINET | G_DRAWER),
    );
    let links: [RigidBodyHandle; ARM_DOF + 1] = std::array::from_fn(|i| {
        let builder = match (i, arm) {
            (0, _) => RigidBodyBuilder::fixed(),
            (_, ArmDrive::Kinematic) => RigidBodyBuilder::kinematic_position_based(),
            (_, ArmDrive::Motors) => RigidBodyBuilder::dynamic()
                .gravity_scale(0.0)
                .can_sleep(false),
        };
        let body = physics.insert_body(builder.pose(pose_f32(&(base * poses[i]))));
        attach_link(
            physics,
            body,
            urdf_link(chain, &chain.links[i]),
            &Isometry3::identity(),
            arm_look,
        );
        body
    });
    attach_link(
        physics,
        links[ARM_DOF],
        urdf_link(chain, "panda_hand"),
        &chain.hand,
        arm_look,
    );
    let arm_joints = match arm {
        ArmDrive::Kinematic => None,
        ArmDrive::Motors => Some(arm_multibody(physics, chain, &links, q)),
    };
    let hand_pose = base * poses[ARM_DOF] * chain.hand;
    let finger_look = (
        Material::Finger,
        groups(G_FINGER, G_OBJECT | G_TABLE | G_CABINET | G_DRAWER),
    );
    let mut fingers = [links[0]; 2];
    let mut finger_joints = Vec::with_capacity(2);
    for (k, f) in chain.fingers.iter().enumerate() {
        let open = Translation3::from(f.axis.into_inner() * f.upper);
        let pose = hand_pose * f.origin * open;
        let body = physics.insert_body(
            RigidBodyBuilder::dynamic()
                .gravity_scale(0.0)
                .can_sleep(false)
                .pose(pose_f32(&pose)),
        );
        attach_link(
            physics,
            body,
            urdf_link(chain, &f.link),
            &Isometry3::identity(),
            finger_look,
        );
        physics.bodies[body].set_additional_mass(opts.finger_extra_mass, true);
        let frame2 = x_onto(&f.axis);
        let (stiffness, max_force) = finger_gains(opts);
        let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
            .local_frame1(pose_f32(&(chain.hand * f.origin * frame2)))
            .local_frame2(pose_f32(&frame2))
            .limits(JointAxis::LinX, [0.0, f.upper as f32])
            .motor_model(JointAxis::LinX, MotorModel::ForceBased)
            .motor_position(JointAxis::LinX, f.upper as f32, stiffness, FINGER_DAMPING)
            .motor_max_force(JointAxis::LinX, max_force)
            .contacts_enabled(false);
        finger_joints.push(
            physics
                .impulse_joints
                .insert(links[ARM_DOF], body, joint, true),
        );
        fingers[k] = body;
    }
    RobotHandles {
        links,
        arm_joints,
        fingers,
        finger_joints: finger_joints.try_into().expect("two fingers"),
    }
}

/// The arm's seven revolute multibody joints between `links`, motors holding `q`, multibody
/// coordinates set to `q` where the links already are.
fn arm_multibody(
    physics: &mut PhysicsWorld,
    chain: &Chain,
    links: &[RigidBodyHandle; ARM_DOF + 1],
    q: &[f64; ARM_DOF],
) -> [MultibodyJointHandle; ARM_DOF] {
    let handles: [MultibodyJointHandle; ARM_DOF] = std::array::from_fn(|i| {
        let joint = arm_joint(&chain.joints[i], q[i]);
        physics
            .multibody_joints
            .insert(links[i], links[i + 1], joint, true)
            .expect("the arm is a chain: no joint closes a loop")
    });
    let (mb, _) = physics
        .multibody_joints
        .get_mut(handles[0])
        .expect("just inserted");
    // The root pose comes from link 0; a first pass also settles the root's (fixed) type,
    // hence the dof count, before the coordinates (which start at zero) are moved to `q`.
    mb.forward_kinematics(&physics.bodies, true);
    mb.apply_displacements(&q.map(|v| v as Real));
    mb.forward_kinematics(&physics.bodies, true);
    mb.update_rigid_bodies(&mut physics.bodies, true);
    handles
}

/// Revolute arm joint `j` (its frame's x axis onto the URDF axis), its motor holding `q0`. No
/// joint limits: the IK keeps the targets inside them.
fn arm_joint(j: &ArmJoint, q0: f64) -> GenericJoint {
    let frame = x_onto(&j.axis);
    GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
        .local_frame1(pose_f32(&(j.origin * frame)))
        .local_frame2(pose_f32(&frame))
        .motor_position(JointAxis::AngX, q0 as f32, MOTOR_STIFFNESS, MOTOR_DAMPING)
        .contacts_enabled(false)
        .build()
}

/// Damping of the finger motors, N s/m.
const FINGER_DAMPING: f32 = 5.0;

/// Finger spring (N/m) and force cap (N): the grip equals `grip_force` at `GRIP_HALF_WIDTH`.
fn finger_gains(opts: &WorldOptions) -> (f32, f32) {
    (opts.grip_force / GRIP_HALF_WIDTH, 2.0 * opts.grip_force)
}

/// Half extents of the soap box (8.75 x 4.9 x 3.5 cm, spec §4).
pub const SOAP_HALF: [f32; 3] = [0.04375, 0.0245, 0.0175];

/// Points of an ellipsoid with semi-axes `r`, for a convex hull (flat facets keep it from rolling).
fn ellipsoid_points(r: [f32; 3]) -> Vec<Vector> {
    let (lon, lat) = (12, 7);
    let mut pts = Vec::with_capacity(lon * lat + 2);
    pts.push(Vector::new(0.0, 0.0, r[2]));
    pts.push(Vector::new(0.0, 0.0, -r[2]));
    for i in 1..=lat {
        let th = std::f32::consts::PI * i as f32 / (lat + 1) as f32;
        for k in 0..lon {
            let ph = std::f32::consts::TAU * k as f32 / lon as f32;
            pts.push(Vector::new(
                r[0] * th.sin() * ph.cos(),
                r[1] * th.sin() * ph.sin(),
                r[2] * th.cos(),
            ));
        }
    }
    pts
}

/// The collider of an object kind, with its mass and look.
pub fn object_collider(kind: ObjectKind) -> ColliderBuilder {
    let (builder, mass) = match kind {
        ObjectKind::Apple => (
            ColliderBuilder::convex_hull(&ellipsoid_points([0.03, 0.03, 0.029])),
            0.12,
        ),
        ObjectKind::Lemon => (
            ColliderBuilder::convex_hull(&ellipsoid_points([0.03, 0.03, 0.027])),
            0.1,
        ),
        ObjectKind::Soap => (
            Some(ColliderBuilder::cuboid(
                SOAP_HALF[0],
                SOAP_HALF[1],
                SOAP_HALF[2],
            )),
            0.15,
        ),
    };
    builder
        .expect("an ellipsoid's points span a volume")
        .mass(mass)
        .friction(1.0)
        .collision_groups(groups(G_OBJECT, Group::ALL))
        .user_data(Material::of(kind) as u128)
}

/// A graspable object at `pose` (x, y, z, qx, qy, qz, qw).
pub fn object(physics: &mut PhysicsWorld, kind: ObjectKind, pose: &[f32; 7]) -> RigidBodyHandle {
    let p = Pose::from_parts(
        Vector::new(pose[0], pose[1], pose[2]),
        Rotation::from_xyzw(pose[3], pose[4], pose[5], pose[6]).normalize(),
    );
    let body = RigidBodyBuilder::dynamic().pose(p).can_sleep(false);
    physics.insert(body, object_collider(kind)).0
}

/// The integration parameters that hold friction grasps at 500 Hz (NOTES, docs/sim.md).
/// The multibody arm is solved in one substep of 8 Gauss-Seidel iterations: Rapier rebuilds a
/// multibody's mass matrix every substep, so one substep builds it once a physics step, and
/// held objects slip less in a lift than with the 4 substeps that the kinematic arm keeps (so
/// its datasets keep their bytes); docs/sim.md, "Solver", compares the settings.
pub fn integration_parameters(settings: &SimSettings) -> IntegrationParameters {
    let (substeps, pgs) = match settings.arm {
        ArmDrive::Motors => (1, 8),
        ArmDrive::Kinematic => (4, 1),
    };
    let mut p = IntegrationParameters {
        dt: 1.0 / settings.physics_hz as Real,
        normalized_prediction_distance: 0.002,
        num_solver_iterations: substeps,
        num_internal_pgs_iterations: pgs,
        ..IntegrationParameters::default()
    };
    p.contact_softness.natural_frequency = 1000.0;
    p
}

/// Cabinet depth (x), width (y) and height (z), metres.
pub const CABINET_SIZE: [f32; 3] = [0.2, 0.26, 0.14];
/// Largest drawer opening, metres (spec §4).
pub const DRAWER_TRAVEL: f32 = 0.13;
/// The drawer-bottom point in the drawer's frame (front face, floor level): the middle of the
/// part that sticks out when fully open.
pub const DRAWER_BOTTOM: [f32; 3] = [0.07, 0.0, 0.02];
/// The handle point in the drawer's frame.
pub const DRAWER_HANDLE: [f32; 3] = [-0.01, 0.0, 0.05];

/// A fixed or drawer-part box: centre and half extents, in the owner's frame.
fn plate(centre: [f32; 3], half: [f32; 3], look: (Material, InteractionGroups)) -> ColliderBuilder {
    ColliderBuilder::cuboid(half[0], half[1], half[2])
        .translation(Vector::from(centre))
        .friction(0.5)
        .collision_groups(look.1)
        .user_data(look.0 as u128)
}

/// The cabinet whose front face is at `d` = (x, y, z, opening), open toward the robot (-x)
/// by `opening`, and its drawer on a prismatic joint with a little friction.
pub fn cabinet(physics: &mut PhysicsWorld, d: &[f32; 4]) -> CabinetHandles {
    let [dx, hy, hz] = CABINET_SIZE.map(|v| v / 2.0);
    let t = 0.01; // wall half-thickness
    let look = (
        Material::Cabinet,
        groups(G_CABINET, G_OBJECT | G_FINGER | G_ARM),
    );
    let cabinet =
        physics.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(d[0], d[1], d[2])));
    for (c, h) in [
        ([dx, 0.0, 2.0 * hz - t], [dx, hy, t]), // top
        ([2.0 * dx - t, 0.0, hz], [t, hy, hz]), // back
        ([dx, hy - t, hz], [dx, t, hz]),        // sides
        ([dx, -hy + t, hz], [dx, t, hz]),
    ] {
        physics
            .colliders
            .insert_with_parent(plate(c, h, look), cabinet, &mut physics.bodies);
    }
    // The drawer: floor, front, back and side walls (outer depth 0.18 m, walls 0.08 m high).
    let look = (
        Material::Drawer,
        groups(G_DRAWER, G_OBJECT | G_FINGER | G_ARM),
    );
    let (depth, wall_h, iy) = (0.18, 0.04, hy - 2.0 * t - 0.005);
    let drawer = physics.insert_body(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(d[0] - d[3], d[1], d[2]))
            .can_sleep(false),
    );
    for (c, h) in [
        ([depth / 2.0, 0.0, t], [depth / 2.0, iy, t]),
        ([t, 0.0, wall_h], [t, iy, wall_h]),
        ([depth - t, 0.0, wall_h], [t, iy, wall_h]),
        ([depth / 2.0, iy - t, wall_h], [depth / 2.0, t, wall_h]),
        ([depth / 2.0, -iy + t, wall_h], [depth / 2.0, t, wall_h]),
        // The handle bar in front.
        (
            [DRAWER_HANDLE[0], 0.0, DRAWER_HANDLE[2]],
            [0.02, 0.05, 0.008],
        ),
    ] {
        physics.colliders.insert_with_parent(
            plate(c, h, look).mass(0.1),
            drawer,
            &mut physics.bodies,
        );
    }
    // Opening = -(joint coordinate along x); friction as a damped velocity motor.
    let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
        .local_anchor1(Vector::new(0.0, 0.0, 0.0))
        .local_anchor2(Vector::new(0.0, 0.0, 0.0))
        .limits(JointAxis::LinX, [-DRAWER_TRAVEL, 0.0])
        .motor_velocity(JointAxis::LinX, 0.0, 2.0)
        .contacts_enabled(false);
    let joint = physics.impulse_joints.insert(cabinet, drawer, joint, true);
    CabinetHandles {
        cabinet,
        drawer,
        joint,
    }
}

/// One scene's physics and its controller state.
pub struct World {
    pub physics: PhysicsWorld,
    pub chain: &'static Chain,
    pub robot: RobotHandles,
    /// One body per `Scene::objects` entry, same order.
    pub objects: Vec<RigidBodyHandle>,
    pub cabinet: Option<CabinetHandles>,
    /// Robot base in the world (translation only).
    pub base: Isometry3<f64>,
    pub settings: SimSettings,
    pub opts: WorldOptions,
    /// Last commanded joint targets.
    q_cmd: [f64; ARM_DOF],
    /// Last commanded grasp point, world frame (the 4 cm per-axis limit counts from here).
    ee_cmd: Vector3<f64>,
    down: UnitQuaternion<f64>,
    /// Physics steps taken so far.
    pub physics_steps: u64,
}

impl World {
    /// Build the world of `scene`: objects at their stored poses, robot at the neutral pose.
    pub fn new(scene: &Scene, settings: &SimSettings, opts: &WorldOptions) -> Self {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::new(0.0, 0.0, -9.81);
        physics.integration_parameters = integration_parameters(settings);
        // World: table, robot, objects, cabinet.
        table(&mut physics, opts.table_friction);
        let chain = Chain::panda();
        let [bx, by, bz] = scene.robot_base.map(f64::from);
        let base = Isometry3::translation(bx, by, bz);
        let robot = panda(&mut physics, chain, &base, &NEUTRAL, settings.arm, opts);
        let objects = scene
            .objects
            .iter()
            .map(|o| object(&mut physics, o.kind, &o.pose))
            .collect();
        let cabinet = scene.drawer.map(|d| cabinet(&mut physics, &d));
        let down = chain.down_rotation();
        let ee_cmd = (base * chain.forward(&NEUTRAL)).translation.vector;
        Self {
            physics,
            chain,
            robot,
            objects,
            cabinet,
            base,
            settings: settings.clone(),
            opts: *opts,
            q_cmd: NEUTRAL,
            ee_cmd,
            down,
            physics_steps: 0,
        }
    }

    /// One physics step.
    pub fn step_physics(&mut self) {
        self.physics.step();
        self.physics_steps += 1;
    }

    /// Refresh the collision view without moving anything (before rendering a fresh world).
    pub fn update_queries(&mut self) {
        self.physics.detect_collisions(&(), &());
    }

    /// Measured grasp point, world frame.
    pub fn ee(&self) -> [f32; 3] {
        let link7 = pose_f64(self.physics.bodies[self.robot.links[ARM_DOF]].position());
        let p = (link7 * self.chain.grasp_from_link7()).translation.vector;
        [p.x as f32, p.y as f32, p.z as f32]
    }

    /// Pose of object `i`: x, y, z, qx, qy, qz, qw.
    pub fn object_pose(&self, i: usize) -> [f32; 7] {
        let p = self.physics.bodies[self.objects[i]].position();
        let (t, r) = (p.translation, p.rotation);
        [t.x, t.y, t.z, r.x, r.y, r.z, r.w]
    }

    /// Drawer-bottom and handle points, world frame, when the scene has a cabinet.
    pub fn drawer_points(&self) -> Option<([f32; 3], [f32; 3])> {
        let c = self.cabinet?;
        let p = self.physics.bodies[c.drawer].position();
        let at = |v: [f32; 3]| p.transform_point(Vector::from(v)).to_array();
        Some((at(DRAWER_BOTTOM), at(DRAWER_HANDLE)))
    }

    /// Drawer opening now (0 = shut), metres.
    pub fn drawer_opening(&self) -> Option<f32> {
        let c = self.cabinet?;
        let cab = self.physics.bodies[c.cabinet].translation();
        Some(cab.x - self.physics.bodies[c.drawer].translation().x)
    }

    /// Whether `p` (world) lies inside the drawer's walls, below their tops.
    pub fn in_drawer(&self, p: [f32; 3]) -> bool {
        let Some(c) = self.cabinet else { return false };
        let local = self.physics.bodies[c.drawer]
            .position()
            .inverse_transform_point(Vector::from(p));
        let half_y = CABINET_SIZE[1] / 2.0 - 0.025;
        (0.02..0.16).contains(&local.x) && local.y.abs() < half_y && (0.0..0.1).contains(&local.z)
    }

    /// Current finger openings (m each), left then right.
    pub fn finger_openings(&self) -> [f32; 2] {
        self.robot.finger_joints.map(|h| {
            let j = self.physics.impulse_joints.get(h).expect("a finger joint");
            let (a, b) = (
                &self.physics.bodies[j.body1()],
                &self.physics.bodies[j.body2()],
            );
            let f1 = *a.position() * j.data.local_frame1;
            let f2 = *b.position() * j.data.local_frame2;
            f1.rotation
                .inverse()
                .mul_vec3(f2.translation - f1.translation)
                .x
        })
    }

    fn set_fingers(&mut self, open: bool) {
        let (stiffness, _) = finger_gains(&self.opts);
        for (k, h) in self.robot.finger_joints.into_iter().enumerate() {
            let target = if open {
                self.chain.fingers[k].upper as f32
            } else {
                0.0
            };
            if let Some(j) = self.physics.impulse_joints.get_mut(h, true) {
                j.data
                    .set_motor_position(JointAxis::LinX, target, stiffness, FINGER_DAMPING);
            }
        }
    }

    /// Pose the arm's links at `q` for the next physics step.
    fn set_arm(&mut self, q: &[f64; ARM_DOF]) {
        let poses = self.chain.link_poses(q);
        for (h, pose) in self.robot.links.iter().zip(&poses).skip(1) {
            let world = pose_f32(&(self.base * pose));
            self.physics.bodies[*h].set_next_kinematic_position(world);
        }
    }

    /// Arm motor targets for the next physics step: where the joints should be now, and how
    /// fast they should move.
    fn drive_arm(&mut self, q: &[f64; ARM_DOF], qd: &[f64; ARM_DOF]) {
        let Some(joints) = self.robot.arm_joints else {
            return;
        };
        for (i, h) in joints.iter().enumerate() {
            let (mb, id) = self
                .physics
                .multibody_joints
                .get_mut(*h)
                .expect("the arm's joints stay in the world");
            let link = mb.link_mut(id).expect("a joint's own link");
            link.joint.data.set_motor(
                JointAxis::AngX,
                q[i] as Real,
                qd[i] as Real,
                MOTOR_STIFFNESS,
                MOTOR_DAMPING,
            );
        }
    }

    /// Distance from the measured grasp point to where the commanded joints put it, metres.
    pub fn tracking_error(&self) -> f32 {
        let want = (self.base * self.chain.forward(&self.q_cmd))
            .translation
            .vector;
        let [x, y, z] = self.ee().map(f64::from);
        (Vector3::new(x, y, z) - want).norm() as f32
    }

    /// One 25 Hz control step toward the absolute target (x, y, z, gripper): move at most
    /// `max_step_m` per axis, solve IK with the gripper down, track it for `substeps` physics
    /// steps. Returns the measured grasp point afterwards. A gripper value above 0 opens, any
    /// other (NaN included) closes.
    pub fn control_step(&mut self, target: [f32; 4]) -> [f32; 3] {
        let lim = self.settings.max_step_m as f64;
        let goal = Vector3::new(target[0] as f64, target[1] as f64, target[2] as f64);
        // A non-finite target (a diverged model) holds the commanded point instead of poisoning
        // the physics.
        let goal = if goal.iter().all(|v| v.is_finite()) {
            goal
        } else {
            self.ee_cmd
        };
        let step = (goal - self.ee_cmd).map(|d| d.clamp(-lim, lim));
        self.ee_cmd += step;
        let local =
            self.base.inverse() * Isometry3::from_parts(Translation3::from(self.ee_cmd), self.down);
        let sol = self
            .chain
            .inverse(&local, &self.q_cmd, &IkOptions::default());
        self.set_fingers(target[3] > 0.0);
        // The joints follow the straight joint-space path from the last solution to this one at
        // constant speed: kinematic links are placed where it ends each physics step, motors
        // get where it is now and its velocity.
        let n = self.settings.substeps.max(1);
        let from = self.q_cmd;
        let at = |a: f64| -> [f64; ARM_DOF] {
            std::array::from_fn(|i| from[i] + a * (sol.q[i] - from[i]))
        };
        let dt = self.physics.integration_parameters.dt as f64;
        let qd: [f64; ARM_DOF] =
            std::array::from_fn(|i| (sol.q[i] - self.q_cmd[i]) / (n as f64 * dt));
        for s in 0..n {
            match self.settings.arm {
                ArmDrive::Kinematic => self.set_arm(&at((s + 1) as f64 / n as f64)),
                ArmDrive::Motors => self.drive_arm(&at(s as f64 / n as f64), &qd),
            }
            self.step_physics();
        }
        self.q_cmd = sol.q;
        // Motors hold there until the next command (physics stepped directly, e.g. settling).
        self.drive_arm(&sol.q, &[0.0; ARM_DOF]);
        self.ee()
    }

    /// Hold still (targets unchanged) for `steps` control steps with the given gripper command.
    pub fn idle(&mut self, steps: usize, gripper: f32) {
        let e = self.ee_cmd;
        for _ in 0..steps {
            self.control_step([e.x as f32, e.y as f32, e.z as f32, gripper]);
        }
    }
}
